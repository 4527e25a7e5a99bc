"""Unit conversions between what a CO2 sensor reports (ppm by volume) and the model's mg/m^3 (eq. 1)."""

from __future__ import annotations

CO2_MOLAR_MASS_G_MOL = 44.0095
GAS_CONSTANT_J_MOL_K = 8.314462618


def co2_mg_m3_per_ppm(temperature_c: float = 25.0, pressure_hpa: float = 1013.25) -> float:
    """mg/m^3 of CO2 per ppm by volume, from the ideal gas law: M p / (R T) * 1e-6 * 1e3 (1.7989 at 25 C)."""
    molar_volume_m3 = GAS_CONSTANT_J_MOL_K * (temperature_c + 273.15) / (pressure_hpa * 100.0)
    return CO2_MOLAR_MASS_G_MOL / molar_volume_m3 * 1e-3  # g/m^3 per mol fraction * 1e-6 * 1e3 mg/g


def ppm_to_mg_m3(ppm: float, temperature_c: float = 25.0, pressure_hpa: float = 1013.25) -> float:
    return ppm * co2_mg_m3_per_ppm(temperature_c, pressure_hpa)


def mg_m3_to_ppm(mg_m3: float, temperature_c: float = 25.0, pressure_hpa: float = 1013.25) -> float:
    return mg_m3 / co2_mg_m3_per_ppm(temperature_c, pressure_hpa)
