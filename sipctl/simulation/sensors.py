"""What a sampled controller sees (issue 19): the state through a sensor that is noisy,
quantised and late, and rates that are measured or estimated from the angles.

A :class:`Sensor` is the measurement model of a run with ``control_rate``: at each control
instant ``t_k = k / rate`` the law is given, instead of the true state ``x(t_k)``,

1. the true state at ``t_k - delay`` (read off the integrator's dense output, so a ``delay``
   that is not a multiple of the period is exact; before ``t = 0`` the initial state: the robot
   rests there until it starts);
2. plus Gaussian noise of standard deviation ``noise_std`` (two values: on the angles; four:
   on the angles and the rates), drawn from ``numpy.random.default_rng(seed)``, ``n_x``
   standard normals per sample in sample order, so a seed gives the same run bit for bit;
3. with the angles quantised to ``quantize`` rad (``Q round(q / Q)``; the rates are not);
4. and the rates ``velocity="measured"`` (the default: the sensor's own, with their noise), or
   ``"difference"``: the backward difference of the measured angles, ``(q_k - q_k-1) rate``
   (the initial rates at ``k = 0``), optionally through a first-order low-pass of cut-off
   ``cutoff`` Hz, discretised exactly, ``v_k = v_k-1 + a (d_k - v_k-1)``,
   ``a = 1 - exp(-2 pi cutoff / rate)``, from ``v_-1`` = the initial rates.

``measured`` is the default because it is what every run without a sensor model does (the law
reads the true rates): a sensor with no noise, no quantisation and no delay gives exactly the
run of ``control_rate`` alone. ``difference`` is what a robot with bend sensors only would do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sipctl import checks
from sipctl.errors import ParameterError
from sipctl.params import MAX_PARAMETER

VELOCITY = ("measured", "difference")  # how the law's rates are had
MIN_QUANTUM = 1e-12  # rad: below this q / Q overflows or the quantisation is below round-off


@dataclass(frozen=True)
class Sensor:
    """A measurement model (module docstring); the defaults are the ideal sensor."""

    noise_std: tuple[float, ...] = ()  # rad (angles), rad/s (rates, if four values)
    seed: int = 0
    quantize: float | None = None  # rad
    delay: float = 0.0  # s
    velocity: str = "measured"
    cutoff: float | None = None  # Hz: low-pass of the differenced rates

    def __post_init__(self) -> None:
        try:
            std = tuple(float(v) for v in np.ravel(np.asarray(self.noise_std, dtype=float)))
        except (TypeError, ValueError):
            raise ParameterError(f"noise_std must be 2 or 4 numbers, got {self.noise_std!r}",
                                 "noise_std") from None
        if std and len(std) not in (2, 4):
            raise ParameterError(f"noise_std takes 2 values (angles, rad) or 4 (and rates, rad/s), "
                                 f"got {len(std)}", "noise_std")
        if not all(math.isfinite(v) and 0 <= v <= MAX_PARAMETER for v in std):
            raise ParameterError(f"noise_std must be finite and >= 0 (at most {MAX_PARAMETER:g}), got "
                                 f"{list(std)}", "noise_std")
        object.__setattr__(self, "noise_std", std)
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) \
                or not 0 <= int(self.seed) < 2**64:
            raise ParameterError(f"seed must be an integer >= 0, got {self.seed!r}", "seed")
        object.__setattr__(self, "seed", int(self.seed))
        if self.quantize is not None:
            quantize = checks.positive("quantize", self.quantize, "rad")
            if not MIN_QUANTUM <= quantize <= MAX_PARAMETER:
                raise ParameterError(f"quantize must be within [{MIN_QUANTUM:g}, {MAX_PARAMETER:g}] rad, got "
                                     f"{quantize:g}", "quantize")
            object.__setattr__(self, "quantize", quantize)
        delay = checks.number("delay", self.delay)
        if not 0 <= delay <= MAX_PARAMETER:
            raise ParameterError(f"delay must be >= 0 s (at most {MAX_PARAMETER:g}), got {delay:g}", "delay")
        object.__setattr__(self, "delay", delay)
        if self.velocity not in VELOCITY:
            raise ParameterError(f"velocity_filter must be one of {', '.join(VELOCITY)}, got "
                                 f"{self.velocity!r}", "velocity_filter")
        if self.cutoff is not None:
            if self.velocity != "difference":
                raise ParameterError("velocity_cutoff low-passes the differenced rates: it needs "
                                     "velocity_filter difference", "velocity_cutoff", "velocity_filter")
            object.__setattr__(self, "cutoff", checks.positive("velocity_cutoff", self.cutoff, "Hz"))
        if len(std) == 4 and self.velocity == "difference" and any(std[2:]):
            raise ParameterError("noise on the rates needs measured rates (velocity_filter measured); "
                                 "differenced rates carry the angles' noise", "noise_std", "velocity_filter")

    @property
    def ideal(self) -> bool:
        """Does the law see the true state (no noise, quantisation, delay, or estimated rates)?"""
        return (not any(self.noise_std) and self.quantize is None and self.delay == 0
                and self.velocity == "measured")

    def to_dict(self) -> dict:
        """The settings of a run's files (``.params.json``)."""
        return {"noise_std": list(self.noise_std), "seed": self.seed, "quantize": self.quantize,
                "delay": self.delay, "velocity_filter": self.velocity, "velocity_cutoff": self.cutoff}

    def reader(self, rate: float, x0: np.ndarray) -> Reader:
        """A fresh reader of this sensor for one run at ``rate`` Hz from ``x0``."""
        return Reader(self, rate, np.asarray(x0, dtype=float))


def check_sampled(sensor: Sensor | None, control_rate: float | None,
                  given: tuple[str, ...] = ("noise_std", "quantize", "delay", "velocity_filter")) -> None:
    """Refuse a sensor other than the ideal one without ``control_rate`` (a sensor is sampled);
    ``given``: the settings that asked for it."""
    if sensor is not None and not sensor.ideal and control_rate is None:
        raise ParameterError(f"a sensor is sampled: {', '.join(given)} need{'s' if len(given) == 1 else ''} "
                             "control_rate", "control_rate", *given)


class Reader:
    """One run's sensor: :meth:`read` turns the true (delayed) state of each control instant,
    in order ``k = 0, 1, ...``, into what the law is given (module docstring, steps 2-4)."""

    def __init__(self, sensor: Sensor, rate: float, x0: np.ndarray) -> None:
        self.sensor, self.rate = sensor, rate
        self.nq = len(x0) // 2
        self.rng = np.random.default_rng(sensor.seed)
        std = np.zeros(len(x0))
        std[:len(sensor.noise_std)] = sensor.noise_std
        self.std = std
        self.q_before: np.ndarray | None = None
        self.v = x0[self.nq:].copy()  # the filtered rates before k = 0
        self.alpha = None if sensor.cutoff is None else 1.0 - math.exp(-2 * math.pi * sensor.cutoff / rate)

    def read(self, x: np.ndarray, dt: float | None = None) -> np.ndarray:
        """The state the law is given for the true state ``x`` of the next control instant,
        ``dt`` after the one before (default the period; shorter at a run's end that is not a
        whole number of periods: the difference and the low-pass take the time that passed)."""
        s, nq = self.sensor, self.nq
        noisy = x + self.std * self.rng.standard_normal(len(x))
        q, dq = noisy[:nq], noisy[nq:]
        if s.quantize is not None:
            q = s.quantize * np.round(q / s.quantize)
        if s.velocity == "difference":
            if self.q_before is None:
                dq = self.v
            else:
                dq = (q - self.q_before) * self.rate if dt is None else (q - self.q_before) / dt
                if s.cutoff is not None:
                    alpha = self.alpha if dt is None else 1.0 - math.exp(-2 * math.pi * s.cutoff * dt)
                    dq = self.v + alpha * (dq - self.v)
            self.v = dq
        self.q_before = q
        return np.r_[q, dq]
