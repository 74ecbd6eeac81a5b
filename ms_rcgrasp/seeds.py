"""Episode seeds by purpose, in disjoint ranges: what a policy trains on is never what judges it.

`reset(seed=s)` fixes an episode (cup position and yaw, arm noise, scripted starts), so a seed
range is a set of episodes. Demos, initial-state pools and training episodes draw from their own
ranges; the *evaluation* range judges runs while presets are tuned, and the *test* range is used
only by the final benchmark rows, never for tuning. The ranges are checked disjoint at import.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SeedRange:
    name: str
    start: int
    size: int

    @property
    def stop(self) -> int:
        return self.start + self.size

    def seed(self, index: int) -> int:
        """The range's `index`-th seed; an index past its end is an error, not an overlap."""
        if not 0 <= index < self.size:
            raise ValueError(f"{self.name} seed index {index} outside 0..{self.size - 1}")
        return self.start + index

    def __contains__(self, seed: int) -> bool:
        return self.start <= seed < self.stop


DEMO = SeedRange("demo", 0, 50_000)
POOL = SeedRange("pool", 50_000, 50_000)
EVALUATION = SeedRange("evaluation", 100_000, 100_000)
TEST = SeedRange("test", 200_000, 100_000)
TRAINING = SeedRange("training", 1_000_000, 2**31 - 1_000_000)
RANGES = (DEMO, POOL, EVALUATION, TEST, TRAINING)


def check_disjoint(ranges: tuple[SeedRange, ...] = RANGES) -> None:
    ordered = sorted(ranges, key=lambda r: r.start)
    for a, b in zip(ordered[:-1], ordered[1:]):
        if a.stop > b.start:
            raise ValueError(f"seed ranges {a.name} [{a.start}, {a.stop}) and {b.name} [{b.start}, {b.stop}) overlap")


def training_seed(stream: int, episode: int) -> int:
    """Seed of a rollout stream's `episode`-th training episode. Streams (one per worker and
    phase launch) are spread over the training range by a large odd stride, so two workers
    rarely replay an episode and none ever plays an evaluation, test, demo or pool episode."""
    return TRAINING.seed((stream * 1_000_003 + episode) % TRAINING.size)


check_disjoint()
