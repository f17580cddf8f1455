"""Plants: modal models, the catalogue (NSS benchmark, servo writer FEA), FRD data."""

from designer.plants.catalogue import (
    NSS_TS_S,
    NSS_V1_KP,
    NSS_V2_KP,
    PlantCase,
    catalogue_cases,
    catalogue_plant,
    nss_v1,
    nss_v1_cases,
    nss_v2,
    nss_v2_cases,
    servo_writer_fea,
)
from designer.plants.frd import FrequencyResponseData, read_frd_csv
from designer.plants.modal import DiscretePlant, ModalPlant, Mode

__all__ = [
    "Mode", "ModalPlant", "DiscretePlant", "FrequencyResponseData", "read_frd_csv",
    "PlantCase", "nss_v1", "nss_v2", "nss_v1_cases", "nss_v2_cases", "servo_writer_fea",
    "catalogue_plant", "catalogue_cases", "NSS_TS_S", "NSS_V1_KP", "NSS_V2_KP",
]
