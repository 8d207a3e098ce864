"""The demo (`epsrig demo`): the investigation of a simulated rig with one hidden effect, drawn at
random (seeded) and revealed only at the end."""

from __future__ import annotations

import random
import time
from dataclasses import dataclass
from pathlib import Path

from epsrig.config import logs_dir


@dataclass
class DemoSetup:
    """The demo's draw: the seed of the draw and of the rig, the hidden effect, the output folder."""

    seed: int
    hidden: str
    out: Path

    @property
    def sets(self) -> list[str]:
        """The `--set` that hides the effect in the simulated rig's physics."""
        return [f"rig.sim.effects.{self.hidden}.enabled=true"]


def demo_setup(effects: tuple[str, ...], seed: int | None = None, effect: str | None = None,
               out: str | Path | None = None) -> DemoSetup:
    """The seed (drawn at random without `seed`), the hidden effect (`effect`, else one of the
    simulator `effects` drawn with the seed) and the output folder (`out`, else logs/demo-<time>),
    created."""
    seed = seed if seed is not None else random.SystemRandom().randrange(1000)
    hidden = effect or random.Random(seed).choice(effects)
    folder = Path(out) if out else logs_dir() / time.strftime("demo-%Y%m%d-%H%M%S")
    folder.mkdir(parents=True, exist_ok=True)
    return DemoSetup(seed, hidden, folder)
