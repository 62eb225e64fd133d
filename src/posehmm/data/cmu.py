"""The CMU trials this project labels by action (from the CMU motion index).

Lives in :mod:`posehmm.data` so that :mod:`posehmm.data.download` can use it without importing
upward; :mod:`posehmm.datasets` re-exports it.
"""

from __future__ import annotations

__all__ = ["CMU_ACTIONS"]

# Action -> CMU trial ids (from the CMU motion index; only the trials this project uses).
CMU_ACTIONS: dict[str, tuple[str, ...]] = {
    "walking": tuple(f"35_{i:02d}" for i in [*range(1, 17), *range(28, 35)]) + ("02_01", "02_02", "16_15"),
    "running": tuple(f"35_{i:02d}" for i in range(17, 27)) + ("09_07", "02_03"),
    "boxing": ("13_17", "02_05"),          # 02_05: "punch/strike"
}
