"""Arm-moves per second of the rollout back-ends: serial loop, batched (B = 200), MuJoCo loop.

Run: ``python benchmarks/bench_rollout.py [--json] [--repeats N] [--mode hand|full_arm|both]``.
The measurement lives in :mod:`oscar_kit.bench.rollout` (also ``oscar-kit bench``); see its
docstring for the workload and how the rates are taken. The MuJoCo reference needs
``pip install mujoco``.
"""

from __future__ import annotations

import sys

from oscar_kit.bench.rollout import main

if __name__ == "__main__":
    sys.exit(main())
