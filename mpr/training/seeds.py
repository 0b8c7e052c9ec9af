"""The seeded generators of a training run: one stream per use, seeded by (seed, epoch[, step]).

The stream labels are part of the seeds: changing them changes runs.
"""

from __future__ import annotations

import numpy as np

#: Stream labels: the epoch plan, query augmentation, the mining pool, torch's generator.
PLAN, AUGMENT, POOL, TORCH = 1, 2, 3, 4


def generator(seed: int, *stream: int) -> np.random.Generator:
    """The numpy generator of one stream."""
    return np.random.default_rng([seed, *stream])


def torch_seed(seed: int, epoch: int, step: int, part: int = 0) -> int:
    """The torch seed of one step (``part``: which slice of a step split over processes or
    accumulation steps; part 0 keeps the one-process seed)."""
    entropy = [seed, epoch, step, TORCH] + ([part] if part else [])
    words = np.random.SeedSequence(entropy).generate_state(2, np.uint32)
    return int(words[0]) << 32 | int(words[1])


def augment_generator(seed: int, epoch: int, step: int, part: int = 0) -> np.random.Generator:
    """The generator one slice of a step draws its query augmentation from."""
    return generator(seed, epoch, step, AUGMENT, *([part] if part else []))
