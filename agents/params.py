"""The parameters of the update rules (paper, section 5 and figs 5 and 11)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

InitiatorShift = Literal["away", "toward"]
INITIATOR_SHIFTS: tuple[InitiatorShift, ...] = ("away", "toward")


@dataclass(frozen=True, kw_only=True)
class GameParams:
    """Every parameter of the paper's update rules; defaults are the paper's (de Boer's) values.

    ``shift_factor`` is not given in the paper (docs/paper-notes.md says how it was chosen).
    ``initiator_shift`` picks the reading of fig. 11 used by the initiator-learns game: "away"
    is the printed formula ``a + s (a - a'_rec)``, "toward" the text's ``a + s (a'_rec - a)``.
    """

    add_probability: float = 0.02
    min_uses: int = 5
    throwaway_threshold: float = 0.7
    shift_threshold: float = 0.5
    shift_factor: float = 0.3
    initiator_shift: InitiatorShift = "away"

    def __post_init__(self) -> None:
        for name in ("add_probability", "throwaway_threshold", "shift_threshold"):
            value = getattr(self, name)
            if not (
                isinstance(value, (int, float)) and math.isfinite(value) and 0.0 <= value <= 1.0
            ):
                raise ValueError(f"game.{name} must be a number in [0, 1], got {value!r}")
        if not (math.isfinite(self.shift_factor) and 0.0 < self.shift_factor <= 1.0):
            raise ValueError(f"game.shift_factor must be in (0, 1], got {self.shift_factor!r}")
        if (
            isinstance(self.min_uses, bool)
            or not isinstance(self.min_uses, int)
            or self.min_uses < 0
        ):
            raise ValueError(f"game.min_uses must be a whole number >= 0, got {self.min_uses!r}")
        if self.initiator_shift not in INITIATOR_SHIFTS:
            raise ValueError(
                f"game.initiator_shift must be one of {INITIATOR_SHIFTS}, "
                f"got {self.initiator_shift!r}"
            )
