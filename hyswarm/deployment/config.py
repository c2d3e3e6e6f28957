r"""The optional ``[deployment]`` section: sampled control, delays, loss, saturation, noise.

Absent (or every value at its idealised default) means today's continuous-time model with
instantaneous lossless messages and unbounded acceleration, bit for bit::

    [deployment]
    control_period = 0.02      # s; zero-order hold of (16) between samples; 0 = continuous
    actuation_delay = 0.01     # s; sampling -> applying the acceleration
    comm_delay = [0.01, 0.05]  # s; a number, or [lo, hi] drawn per message from `seed`
    packet_loss = 0.1          # probability in [0, 1) that a message is lost (seeded)
    accel_max = 5.0            # m/s^2; the command is saturated in norm; inf = no limit
    position_noise = 0.01      # m; standard deviation of each position measurement (seeded)
    sensing_period = 0.01      # s; continuous control only: the sensor and radio rate
    seed = 0                   # the run's seed for message delays, losses and noise

Every key is validated here (:class:`~hyswarm.errors.ConfigError` naming
``deployment.KEY``), once; inner code trusts a :class:`Deployment`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from .._fields import Section, check_limit, integer
from .._schema import MAX_STEPS
from ..errors import ConfigError

__all__ = ["KEYS", "SAMPLE_MAX", "Deployment", "check_sample_budget", "parse_deployment",
           "ramp_supported"]

SAMPLE_MAX = 10**5
"""Largest number of controller samples of one deployed run: ``t_end / control_period``, or
``t_end / max_step`` with continuous control (``control_period = 0``; messages and position
measurements every ``sim.max_step``).  The deployed loop (:mod:`.sim`) advances sample by
sample (messages, loss, noise, the held command), about 0.3 ms a sample at 12 agents and 1 ms
at 20 with sub-steps (loaded machine), so the budget is about 30-100 s; the idealised engine's
:data:`hyswarm._schema.MAX_STEPS` (10^7 compiled steps) is far too many for it (found:
``control_period = 1e-7`` with ``t_end = 0.5`` passed that budget and ran for minutes)."""

KEYS: tuple[str, ...] = (
    "control_period",
    "actuation_delay",
    "comm_delay",
    "packet_loss",
    "accel_max",
    "position_noise",
    "seed",
    "sensing_period",
)

SENSING_PERIOD = 0.01
"""Default ``sensing_period`` (s): with continuous control (``control_period = 0``) each agent's
position error is redrawn, and its messages sent, every 10 ms (a 100 Hz sensor and radio)."""


@dataclass(frozen=True)
class Deployment:
    """A validated ``[deployment]`` section (units: seconds, metres, m/s²)."""

    control_period: float = 0.0
    """Sample period of every agent's controller and estimator (s); 0 = continuous."""
    actuation_delay: float = 0.0
    """Latency from sampling to applying the acceleration (s)."""
    comm_delay: tuple[float, float] = (0.0, 0.0)
    """Message delay (s): ``(lo, hi)``; ``lo == hi`` is a constant delay."""
    packet_loss: float = 0.0
    """Probability that one message is lost; the receiver keeps the last value received."""
    accel_max: float = math.inf
    """Norm bound of the commanded acceleration (m/s²); ``inf`` = no limit."""
    position_noise: float = 0.0
    """Standard deviation of each position measurement, per axis (m)."""
    seed: int = 0
    """Seed of the message delays, losses and measurement noise of a run."""
    sensing_period: float = SENSING_PERIOD
    r"""Continuous control only: the sensor and radio rate (s).  With ``position_noise > 0`` the
    measured position is :math:`p(t) + o_k`, the error :math:`o_k \sim \mathcal N(0, \sigma^2 I)`
    redrawn every this many seconds and held in between (an error correlated over one period);
    with a real radio (``comm_delay`` or ``packet_loss``) the messages are sent, and received
    values take effect, at the same instants (a delay ``d`` acts as ``ceil(d / sensing_period)``
    of them), so that a run does not depend on ``sim.max_step``.  With ``control_period > 0``
    both happen at each sample."""

    @property
    def trivial(self) -> bool:
        """Every value at its idealised default: the simulation is today's, bit for bit."""
        return (
            self.control_period == 0.0
            and self.actuation_delay == 0.0
            and self.comm_delay == (0.0, 0.0)
            and self.packet_loss == 0.0
            and math.isinf(self.accel_max)
            and self.position_noise == 0.0
        )

    @property
    def comm_delay_max(self) -> float:
        return self.comm_delay[1]

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["comm_delay"] = list(self.comm_delay)
        d["accel_max"] = "inf" if math.isinf(self.accel_max) else self.accel_max
        return d


def ramp_supported(dep: Deployment) -> bool:
    """(14) is simulated with continuous control, an ideal radio and exact positions only."""
    return (dep.control_period == 0.0 and dep.comm_delay_max == 0.0 and dep.packet_loss == 0.0
            and dep.position_noise == 0.0)  # fmt: skip


def check_sample_budget(dep: Deployment, t_end: float, max_step: float | None, *,
                        t_field: str = "sim.t_end", h_field: str = "sim.max_step") -> None:
    """Refuse a deployed run of more than :data:`SAMPLE_MAX` controller samples.

    Raises :class:`~hyswarm.errors.ConfigError` naming ``deployment.control_period`` (sampled
    control) or ``h_field`` (continuous control: the engine's steps, at most ``max_step``).
    """
    if dep.trivial:
        return
    T = dep.control_period if dep.control_period > 0 else max_step
    if T is None or not T > 0:
        return
    samples = t_end / T
    tau = dep.actuation_delay
    if dep.control_period == 0 and 0 < tau < T and t_end / tau > SAMPLE_MAX:
        # continuous control: a delayed command is read from the last tau seconds, so the
        # steps are at most tau long
        raise ConfigError(
            "deployment.actuation_delay",
            f"{t_field} = {t_end:g} s with continuous control and actuation_delay = {tau:g} s "
            f"(steps at most the delay) is {t_end / tau:.3g} steps, more than the deployed "
            f"loop's budget of {SAMPLE_MAX:.0e} (hyswarm.deployment.config.SAMPLE_MAX)",
        )
    if samples <= SAMPLE_MAX:
        return
    if dep.control_period > 0:
        raise ConfigError(
            "deployment.control_period",
            f"{t_field} = {t_end:g} s at control_period = {T:g} s is {samples:.3g} controller "
            f"samples, more than the deployed loop's budget of {SAMPLE_MAX:.0e} "
            "(hyswarm.deployment.config.SAMPLE_MAX); lengthen the period or shorten the run",
        )
    raise ConfigError(
        h_field,
        f"{t_field} = {t_end:g} s with continuous control (control_period = 0: steps of at "
        f"most max_step = {T:g} s) is {samples:.3g} samples, more than the deployed loop's budget "
        f"of {SAMPLE_MAX:.0e} (hyswarm.deployment.config.SAMPLE_MAX); lengthen {h_field} or "
        "shorten the run",
    )


def _num(value: Any, path: str, *, allow_inf: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(path, f"expected a number, got {value!r}")
    x = float(value)
    if math.isnan(x) or (math.isinf(x) and not (allow_inf and x > 0)):
        raise ConfigError(path, f"expected a finite number, got {value!r}")
    if math.isfinite(x):
        check_limit(abs(x), path)  # the range of hyswarm._schema (10^9 s, 10^6 m, ...)
    return x


def _seconds(value: Any, path: str) -> float:
    x = _num(value, path)
    if x < 0:
        raise ConfigError(path, f"expected a non-negative time in seconds, got {value!r}")
    return x


def parse_deployment(
    data: Any, *, t_end: float | None = None, estimator: str | None = None,
    max_step: float | None = None,
) -> Deployment:
    """Validate the ``[deployment]`` table ``data`` into a :class:`Deployment`.

    ``t_end`` (``sim.t_end``) bounds ``control_period``: a period longer than the run
    is rejected, and so is a run of more than :data:`SAMPLE_MAX` controller samples
    (:func:`check_sample_budget`; ``max_step``: ``sim.max_step``).  ``estimator`` (``estimator.kind``): the deployed loop is simulated for (17)
    and (13); (14) needs its neighbours' accelerations within a period and is refused.

    Raises
    ------
    ConfigError
        Naming ``deployment.KEY``, the value and what was expected.
    """
    sec = Section(data, "deployment")
    sec.reject_unknown(KEYS)
    period = _seconds(sec.get("control_period", 0.0), "deployment.control_period")
    if t_end is not None and period > t_end:
        raise ConfigError(
            "deployment.control_period",
            f"expected a period <= sim.t_end = {t_end:g} s, got {period!r}",
        )
    if t_end is not None and period > 0 and not t_end / period <= MAX_STEPS:
        # found by review: control_period = 1e-300 ran (forever) -- one step at least a period
        raise ConfigError(
            "deployment.control_period",
            f"sim.t_end = {t_end:g} s at control_period = {period:g} s is {t_end / period:.3g} "
            f"periods, more than the budget of {MAX_STEPS:.0e} steps; lengthen the period",
        )
    act = _seconds(sec.get("actuation_delay", 0.0), "deployment.actuation_delay")
    raw = sec.get("comm_delay", 0.0)
    if isinstance(raw, list):
        if len(raw) != 2:
            raise ConfigError(
                "deployment.comm_delay",
                f"expected a delay in seconds or a [lo, hi] pair, got {raw!r}",
            )
        lo = _seconds(raw[0], "deployment.comm_delay")
        hi = _seconds(raw[1], "deployment.comm_delay")
        if lo > hi:
            raise ConfigError("deployment.comm_delay", f"expected lo <= hi, got {raw!r}")
        comm = (lo, hi)
    else:
        d = _seconds(raw, "deployment.comm_delay")
        comm = (d, d)
    loss = _num(sec.get("packet_loss", 0.0), "deployment.packet_loss")
    if not 0.0 <= loss < 1.0:
        raise ConfigError(
            "deployment.packet_loss", f"expected a probability in [0, 1), got {loss!r}"
        )
    amax = _num(sec.get("accel_max", math.inf), "deployment.accel_max", allow_inf=True)
    if amax <= 0:
        raise ConfigError(
            "deployment.accel_max",
            f"expected a positive acceleration bound in m/s^2 (inf = no limit), got {amax!r}",
        )
    noise = _num(sec.get("position_noise", 0.0), "deployment.position_noise")
    if noise < 0:
        raise ConfigError(
            "deployment.position_noise",
            f"expected a non-negative standard deviation in metres, got {noise!r}",
        )
    seed = integer(sec.get("seed", 0), "deployment.seed", minimum=0)
    sense = _seconds(sec.get("sensing_period", SENSING_PERIOD), "deployment.sensing_period")
    if not sense > 0:
        raise ConfigError("deployment.sensing_period",
                          f"expected a positive period in seconds, got {sense!r}")
    sensed = noise > 0 or comm[1] > 0 or loss > 0  # continuous control: a sensor or radio rate
    if t_end is not None and sensed and period == 0 and t_end / sense > SAMPLE_MAX:
        raise ConfigError(
            "deployment.sensing_period",
            f"sim.t_end = {t_end:g} s at sensing_period = {sense:g} s is "
            f"{t_end / sense:.3g} measurements and message exchanges, more than the deployed "
            f"loop's budget of "
            f"{SAMPLE_MAX:.0e} (hyswarm.deployment.config.SAMPLE_MAX)")
    dep = Deployment(period, act, comm, loss, amax, noise, seed, sense)
    if t_end is not None:
        check_sample_budget(dep, t_end, max_step)
    if estimator == "ramp" and not ramp_supported(dep):
        raise ConfigError(
            "deployment",
            "with estimator.kind = 'ramp' (14) only actuation_delay and accel_max are "
            "available: a sampled agent (control_period), delayed or lost messages, or noisy "
            "positions would need its neighbours' accelerations (I+L)x'' = ... within a period "
            "or a neutral delay model that is not defined; use 'pi' (17) or 'dynamic' (13)",
        )
    return dep
