"""What a run or a sweep may ask for, checked before it starts.

A run keeps every output sample (states, torque, and the copies its outputs need), a sweep
keeps a few numbers per run and, per batch call of the pool, the samples of up to one batch
of runs. Before anything is allocated, the memory that needs is estimated from the sizes
(measured per sample and per run, see the constants) and refused, with the estimate and the
limit, when it exceeds :func:`memory_limit`: half the machine's memory (or of the cgroup's
limit, or of ``ulimit -v``), or ``SIPCTL_MAX_MEMORY`` (bytes, or with a suffix: ``4G``, ``512M``).

A run's step attempts are limited too (:data:`MAX_STEP_ATTEMPTS`, every integrator): the
adaptive ones give up when they reach it, and a fixed-step run that would need more steps is
refused before it starts (:func:`check_fixed_steps`).

The ranges of the inputs themselves (physical parameters, gains, states) are in
:mod:`sipctl.params` and :mod:`sipctl.simulation.runner`.
"""

from __future__ import annotations

import math
import os
import re
import resource

from sipctl.errors import ParameterError, setting

# Measured with /usr/bin/time on `sipctl simulate --t-final 1000 --dt 0.001` (1e6 samples):
# about 360 B per sample for the run and 680 B with a CSV written, 435 B with NPZ and a plot.
RUN_BYTES_PER_SAMPLE = 800
# A basin sweep of 20,000 runs took 580 B per run (result arrays, the pool's summaries and
# queue, the saved file); one batch call holds up to a batch of runs' samples with their torque
# evaluations (states, parameters, mapped-call buffers), about 600 B per run and sample.
SWEEP_BYTES_PER_RUN = 1000
SWEEP_BYTES_PER_BATCH_SAMPLE = 600
MAX_STEP_ATTEMPTS = 2_000_000  # step attempts of one run, every integrator (divergence.MAX_ATTEMPTS)
_UNITS = {"": 1, "K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}


def _physical_memory() -> float:
    """The machine's memory, or less: the cgroup's limit, the address-space limit (ulimit -v)."""
    try:
        total = float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        total = math.inf
    try:
        with open("/sys/fs/cgroup/memory.max") as fh:
            text = fh.read().strip()
        if text != "max":
            total = min(total, float(text))
    except (OSError, ValueError):
        pass
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        total = min(total, float(soft))
    return total


def memory_limit() -> float:
    """Bytes a run or sweep may use: ``SIPCTL_MAX_MEMORY`` if set, else half the machine's
    memory (or of the cgroup's limit, or of ``ulimit -v``)."""
    env = os.environ.get("SIPCTL_MAX_MEMORY", "").strip()
    if env:
        match = re.fullmatch(r"(\d+(?:\.\d*)?)\s*([KMGT]?)i?B?", env, flags=re.IGNORECASE)
        if not match:
            raise ParameterError(f"SIPCTL_MAX_MEMORY must be a size such as 4G or 512M, got {env!r}")
        return float(match.group(1)) * _UNITS[match.group(2).upper()]
    return _physical_memory() / 2


def human(n_bytes: float) -> str:
    """``1.5 GB``-style text (binary units); scientific beyond petabytes."""
    if not math.isfinite(n_bytes) or n_bytes >= 2**50:
        return f"{n_bytes:.2g} bytes"
    for unit in ("TB", "GB", "MB", "KB"):
        size = _UNITS[unit[0]]
        if n_bytes >= size:
            return f"{n_bytes / size:.3g} {unit}"
    return f"{n_bytes:.0f} bytes"


def samples(horizon: float, dt: float) -> float:
    """How many output samples ``0, dt, ..., horizon`` has (a float: may be huge)."""
    return math.floor(min(horizon / dt, 1e300)) + 2.0


def _float(n: float) -> float:
    """``n`` as a float, ``inf`` for an integer too large for one."""
    try:
        return float(n)
    except OverflowError:
        return math.inf


def check(need: float, what: str) -> None:
    """Refuse (:class:`ParameterError`, the CLI's exit code 2) when ``need`` bytes exceed
    :func:`memory_limit`."""
    limit = memory_limit()
    if need > limit:
        source = "SIPCTL_MAX_MEMORY" if os.environ.get("SIPCTL_MAX_MEMORY", "").strip() else \
            "half the machine's memory; set SIPCTL_MAX_MEMORY to change it"
        raise ParameterError(f"{what} needs about {human(need)} of memory, more than the limit of "
                             f"{human(limit)} ({source})")


def check_run(horizon: float, dt: float) -> None:
    """A single run to ``horizon`` sampled every ``dt``."""
    n = samples(horizon, dt)
    check(n * RUN_BYTES_PER_SAMPLE, f"a run of {horizon:g} s sampled every {dt:g} s ({n:.3g} samples)")


def check_sweep(runs: float, horizon: float, dt: float, batch: int) -> None:
    """A sweep of ``runs`` runs to ``horizon`` sampled every ``dt``, ``batch`` runs per call of the
    generated batch driver (the manifest's ``batch.size``)."""
    runs = _float(runs)  # --n 1e308: refused, not an overflow
    n = samples(horizon, dt)
    need = runs * SWEEP_BYTES_PER_RUN + min(runs, batch) * n * SWEEP_BYTES_PER_BATCH_SAMPLE + 8 * n
    check(need, f"a sweep of {runs:.4g} runs of {horizon:g} s sampled every {dt:g} s")


def check_points(points: float, bytes_per_point: float, what: str) -> None:
    """``points`` evaluations held at once, ``bytes_per_point`` each."""
    points = _float(points)
    check(points * bytes_per_point, f"{what} ({points:.4g} points)")


def fixed_steps(horizon: float, dt: float, h: float) -> float:
    """How many steps a fixed-step run to ``horizon`` takes with steps of at most ``h`` that
    land on every output sample ``0, dt, 2 dt, ...`` (and on ``horizon``): as
    :mod:`sipctl.simulation.runner` steps (a float: may be huge)."""
    per = max(1.0, math.ceil(min(dt / h, 1e300) - 1e-9))
    full = math.floor(min(horizon / dt, 1e300) + 1e-9)
    rest = horizon - full * dt if full < 1e300 else 0.0
    last = max(1.0, math.ceil(min(rest / h, 1e300) - 1e-9)) if rest > horizon * 1e-12 else 0.0
    return full * per + last


def check_fixed_steps(horizon: float, dt: float, h: float, limit: float = MAX_STEP_ATTEMPTS) -> None:
    """Refuse (:class:`ParameterError`) a fixed-step run that needs more than ``limit`` steps."""
    n = fixed_steps(horizon, dt, h)
    if n > limit:
        raise ParameterError(f"a fixed-step run of {horizon:g} s with steps of {setting('h')} = {h:g} s "
                             f"takes about {n:.3g} steps, more than the limit of {limit:,.0f} step attempts "
                             f"of a run; use a larger {setting('h')} or the adaptive integrator "
                             f"({setting('integrator')} radau)")
