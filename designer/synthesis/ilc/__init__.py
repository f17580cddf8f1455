"""Iterative learning control (report chapters 4 and 5) and norm-optimal ILC.

* :mod:`.spec`: the ``[ilc]`` table;
* :mod:`.filters`: ``Q_ILC`` (eq. 4.10-4.12) and the zero-phase low-pass of eq. 5.17;
* :mod:`.stable_inverse`: the two-sided stable inverse of a loop (a learning filter);
* :mod:`.loops`: the loops a design is made for and certified on;
* :mod:`.certificate`: the convergence certificate of eq. 4.9;
* :mod:`.q_design`: the widest ``Q_ILC`` that certifies a set of plant cases;
* :mod:`.robust_fir`, :mod:`.fir_design`: the FIR ``L`` and ``Q_ILC`` by a cone program over every stable case;
* :mod:`.bound_solver`, :mod:`.bound`: the per-frequency bound of what any certified LTI learning can reach;
* :mod:`.fit_design`: a long FIR fitted to that bound's optimal filter (a measured variant);
* :mod:`.design`: :func:`~.design.design_ilc`, where the design is chosen;
* :mod:`.laws`: the update laws of chapters 4 and 5 as law objects;
* :mod:`.noilc`: norm-optimal ILC as QPs.
"""
