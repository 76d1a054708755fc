"""What an importer kept and why it dropped the rest: nothing is skipped silently."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

__all__ = ["ImportReport"]


@dataclass
class ImportReport:
    """Counts of one import: vehicles read, leader-follower pairs found and kept, and the pairs
    (or vehicles) dropped by reason."""

    source: str
    vehicles: int = 0
    pairs: int = 0
    kept: int = 0
    dropped: Counter[str] = field(default_factory=Counter)

    def drop(self, reason: str, n: int = 1) -> None:
        self.dropped[reason] += n

    def __str__(self) -> str:
        why = "; ".join(f"{n} {reason}" for reason, n in self.dropped.most_common())
        return f"{self.source}: {self.vehicles} vehicles, {self.pairs} leader-follower pairs, {self.kept} kept" + (
            f"; dropped: {why}" if why else ""
        )
