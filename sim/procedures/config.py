"""What to generate, in a module of its own so that the script builder and the runner both read it
without importing each other."""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class ProcedureConfig:
    """What to generate. Defaults: 150 s at 320 x 240, camera 15 fps, control 100 Hz."""

    duration: float = 150.0
    width: int = 320
    height: int = 240
    fps: float = 15.0
    control_hz: float = 100.0
    tasks: tuple[str, ...] | None = None   # fixed task order, "kind" or "kind:seconds" (tests); None: from the seed
    tissue_seed: int | None = None         # None: from the seed (a new anatomy per procedure)
    write_images: bool = True
    tissue_detail: float = 0.12            # fine tissue grain (WorldConfig.tissue_detail)
    texture_size: int = 2048               # tissue texture texels per side (tests: 512 builds faster)
    expert_overrides: dict = field(default_factory=dict)  # ExpertParams fields to override (tests)
