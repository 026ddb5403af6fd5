"""Benchmarks of the toolkit's engines (``oscar-kit bench``) and what they run on.

* :mod:`~oscar_kit.bench.rollout`: arm moves per second of every engine, the vector env, the
  cost by batch size and whole-run wall times;
* :mod:`~oscar_kit.bench.workloads`: the benchmark and test workloads (trials and networks);
* :mod:`~oscar_kit.bench.mujoco_reference`: an independent MuJoCo implementation of the move
  loop, the speed yardstick (``pip install 'oscar_kit[bench]'``).

These are measurements, not rules: nothing in the toolkit's results depends on them.
"""
