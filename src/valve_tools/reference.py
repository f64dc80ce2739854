"""The paper's published figures (Tables 1, 2 and 4), as data.

Each entry holds the paper's simulated value and, where published, its experiment.
Units: pressures in Pa gauge, durations in s, rates in m/s.
"""

from dataclasses import dataclass
from typing import Optional


@dataclass(frozen=True)
class PublishedFigure:
    key: str
    table: str
    label: str
    unit: str
    simulation: float
    experiment: Optional[float] = None


TABLE_1 = (
    PublishedFigure("crack_pressure_4mm", "Table 1", "crack pressure (gauge), 4 mm", "Pa",
                    18.32e5, 17.63e5),
    PublishedFigure("crack_pressure_2mm", "Table 1", "crack pressure (gauge), 2 mm", "Pa",
                    18.32e5, 17.72e5),
    PublishedFigure("duration_4mm", "Table 1", "opening duration, 4 mm", "s", 0.2216, 0.2212),
    PublishedFigure("duration_2mm", "Table 1", "opening duration, 2 mm", "s", 0.5776, 0.5708),
)
TABLE_2 = (
    PublishedFigure("rate_end_phase1_4mm", "Table 2", "rate at end of phase 1, 4 mm", "m/s",
                    1.31, 1.1),
    PublishedFigure("rate_end_phase1_2mm", "Table 2", "rate at end of phase 1, 2 mm", "m/s",
                    1.31, 1.08),
    PublishedFigure("rate_phase2_4mm", "Table 2", "rate during phase 2, 4 mm", "m/s", 0.08, 0.09),
    PublishedFigure("rate_phase2_2mm", "Table 2", "rate during phase 2, 2 mm", "m/s", 0.02, 0.02),
)
TABLE_4 = (
    PublishedFigure("duration_no_oil", "Table 4", "opening duration, no oil, 4 mm", "s", 0.024),
    PublishedFigure("duration_full_oil", "Table 4", "opening duration, fully filled, 4 mm", "s",
                    0.336),
)
ALL_FIGURES = {fig.key: fig for fig in TABLE_1 + TABLE_2 + TABLE_4}

#: The cases behind the figures: orifice diameter (m) and initial air-column length (m).
CASES = {
    "4mm": {"d_orifice": 4e-3},
    "2mm": {"d_orifice": 2e-3},
    "no_oil": {"d_orifice": 4e-3, "x_air": 30e-3},
    "full_oil": {"d_orifice": 4e-3, "x_air": 0.0},
}
