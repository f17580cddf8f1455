"""Design reports: figures and the self-contained HTML / Markdown page."""
