"""The CPU thread policy of the ``autoint`` command, applied once at start-up, before torch
starts its thread pool.

torch's CPU build runs its intra-op parallel regions on a GNU OpenMP (libgomp) pool. Between
regions an idle worker waits. Vocabulary:

- **wait policy**: what an idle OpenMP worker does, ``OMP_WAIT_POLICY``: ``ACTIVE`` (spin,
  i.e. busy-wait, for minutes), ``PASSIVE`` (sleep at once), or unset (libgomp's default: spin
  ``GOMP_SPINCOUNT`` = 300,000 times, a few milliseconds, then sleep).
- **spinning**: on an idle computer it saves a wake-up; on a busy one the spinning worker
  burns the time slice its descheduled sibling needs, every region ends waiting for that
  sibling, and the process crawls while using all its CPUs (measured: the demo's training
  beside four busy single-thread processes on 2 cores ran at 0.39 of its fair share with
  libgomp's default spin, 0.85 sleeping, 0.67 on one thread; ``scripts/bench_under_load.py``,
  docs/benchmarks.md).

`set_wait_policy` puts ``OMP_WAIT_POLICY=PASSIVE`` in the environment unless the user chose a
wait policy (``OMP_WAIT_POLICY``, or libgomp's own ``GOMP_SPINCOUNT``). libgomp reads it once,
when it is loaded (at ``import torch``), so this module is imported first by
``autoint_cli.cli.main``, and importing it applies the policy; processes ``autoint`` starts
inherit it. The thread count is left alone: torch's default (all cores), ``OMP_NUM_THREADS``,
``train.threads`` or ``--threads`` as before (fewer threads under load measured slower than
sleeping workers, see docs/benchmarks.md).
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping

#: The environment variables through which a user sets the wait policy themselves.
WAIT_VARS = ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")


def set_wait_policy(environ: MutableMapping[str, str] = os.environ) -> bool:
    """Put ``OMP_WAIT_POLICY=PASSIVE`` in ``environ`` unless a wait policy is set there (a
    non-empty `WAIT_VARS` variable); True when it did. It takes effect in this process only if
    torch is not imported yet."""
    if any(environ.get(k, "").strip() for k in WAIT_VARS):
        return False
    environ["OMP_WAIT_POLICY"] = "PASSIVE"
    return True


set_wait_policy()
