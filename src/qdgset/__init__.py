"""qdgset: Quality-Diversity generation of physically labelled 6-DoF parallel-jaw grasp datasets.

Conventions (fixed, see docs/conventions.md): metres, kilograms, seconds, radians. A grasp pose
is the 4x4 transform ``T_object_gripper`` of the gripper frame (ACRONYM's Franka convention:
origin at the hand base, +z approach, fingers closing along ±x) expressed in the object mesh frame.
"""

import functools

__version__ = "0.1.0"


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """Version string stored with every result: package version plus the git commit when known
    (asked of git once per process)."""
    import subprocess
    from pathlib import Path

    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5
        )
        if out.returncode == 0 and out.stdout.strip():
            return f"{__version__}+g{out.stdout.strip()}"
    except (OSError, subprocess.SubprocessError):
        pass
    return __version__
