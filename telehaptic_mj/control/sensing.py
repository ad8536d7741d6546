"""What the controllers see of a device: encoders, estimated velocities, delay, the DAC.

* :class:`SensorChain` — encoders, velocity filter, delay and DAC between the physics and
  the controllers, per device and per step, for every simulation; its state is a
  :class:`SensorState` record, stepped by :func:`sensor_chain_kernel`;
* :class:`SensorProfile` — how a device is sensed and driven; :func:`realistic_profile` and
  :func:`ideal_profile` make one, :class:`Sensing` chooses one for a run;
* :func:`encoder_quantum`, :func:`torque_quantum`, :func:`joint_friction`, :func:`levers`
  — a profile's per-joint quanta, back-drive friction and levers.

Metrics are always computed on the true state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from telehaptic_mj.backend.jit import njit
from telehaptic_mj.backend.records import COLUMN, ROW, SHARED
from telehaptic_mj.devices.params import DeviceParams
from telehaptic_mj.errors import OptionError


@dataclass(frozen=True)
class SensorProfile:
    """How a device is sensed and driven (per device; SI units).

    ``position_resolution`` [m] is the nominal resolution at the tip (0: exact angles);
    ``velocity_cutoff`` [Hz] the velocity filter's cut-off (0: the true joint velocity);
    ``delay`` [steps] the readings' age when the controller acts on them; ``noise_std``
    [rad] the standard deviation of white angle noise; ``dac_bits`` the torque DAC's
    resolution (0: exact torques); ``backdrive_friction`` [N] the Coulomb friction felt at
    the tip.
    """

    name: str
    position_resolution: float
    velocity_cutoff: float
    delay: int
    noise_std: float = 0.0
    dac_bits: int = 0
    backdrive_friction: float = 0.0

    def __post_init__(self) -> None:
        for key in ("position_resolution", "velocity_cutoff", "noise_std", "backdrive_friction"):
            v = getattr(self, key)
            if not math.isfinite(v) or v < 0:
                raise OptionError(f"sensing {key} must be finite and >= 0, got {v!r}")
        if self.delay < 0 or self.dac_bits < 0:
            raise OptionError(f"sensing delay and dac_bits must be >= 0: {self.delay}, "
                              f"{self.dac_bits}")
        if self.velocity_cutoff > 0 and self.delay == 0:
            raise OptionError("an estimated velocity needs at least one step of delay")

    @property
    def ideal(self) -> bool:
        return self == ideal_profile()


def levers(p: DeviceParams) -> np.ndarray:
    """Each actuated joint's lever at the nominal pose [m], (3,): l1, l1, l2."""
    return np.array([p.l1, p.l1, p.l2])


def encoder_quantum(p: DeviceParams, profile: SensorProfile) -> np.ndarray:
    """Angle per encoder count [rad], (3,): the tip resolution over each joint's lever
    (0 for exact angles)."""
    return profile.position_resolution / levers(p)


def torque_quantum(p: DeviceParams, profile: SensorProfile) -> np.ndarray:
    """Torque per DAC count [N m], (3,): +- peak force x lever over 2**dac_bits counts
    (0 for exact torques)."""
    if profile.dac_bits == 0:
        return np.zeros(3)
    return 2.0 * p.peak_force * levers(p) / 2.0**profile.dac_bits


def joint_friction(p: DeviceParams, profile: SensorProfile) -> np.ndarray:
    """Coulomb friction torque of theta1..3 [N m], (3,): the tip's back-drive friction
    times each joint's lever.

    The back-drive friction (thesis Section 4.6: 0.06 N at the tip) is physics, not sensing:
    these are the Coulomb friction torques the scene puts on the actuated joints
    (``frictionloss``).
    """
    return profile.backdrive_friction * levers(p)


# Nominal position resolutions at the tip, as SensAble's specifications quote them:
# PHANToM Premium 1.5 "> 860 dpi, 0.03 mm", PHANToM Desktop "> 1100 dpi, 0.023 mm".
RESOLUTION = {"PHANToM 1.5": 0.03e-3, "PHANToM Desktop": 0.023e-3}
VELOCITY_CUTOFF = 20.0
"""[Hz] The drivers' velocity filter. It tracks as well as 50 and 100 Hz with a fraction of
their torque dither from the encoders' counts; a lower cut-off adds lag for little further
gain (docs/models.md, "The device as the controllers see it"; ``telehaptic sweep --param
velocity_cutoff=...`` redoes the comparison)."""
DAC_BITS = 12
"""Assumed torque DAC resolution (a 12-bit converter over +- the peak torque)."""
BACKDRIVE_FRICTION = 0.06
"""[N] Back-drive friction at the tip (thesis Section 4.6)."""


def ideal_profile() -> SensorProfile:
    """Exact angles and velocities, no delay, exact torques, no friction.

    ``ideal`` is the exact, delay-free chain: true angles and velocities, no friction, no
    torque rounding.
    """
    return SensorProfile("ideal", 0.0, 0.0, 0)


def realistic_profile(p: DeviceParams, extra_delay: int = 0, noise_std: float = 0.0,
                      velocity_cutoff: float = VELOCITY_CUTOFF) -> SensorProfile:
    """The device as its drivers see it: quantised encoders, filtered-difference velocity,
    one sample of computation delay (plus ``extra_delay`` steps), a 12-bit DAC and the
    back-drive friction."""
    try:
        res = RESOLUTION[p.name]
    except KeyError:
        raise OptionError(
            f"no encoder resolution known for {p.name!r}; known: {', '.join(RESOLUTION)}"
        ) from None
    return SensorProfile(
        "realistic",
        position_resolution=res,
        velocity_cutoff=velocity_cutoff,
        delay=1 + int(extra_delay),
        noise_std=noise_std,
        dac_bits=DAC_BITS,
        backdrive_friction=BACKDRIVE_FRICTION,
    )


@dataclass(frozen=True)
class Sensing:
    """The run's sensing choice: a profile name and the options that sweeps vary."""

    profile: str = "realistic"
    """"realistic" (default) or "ideal"."""
    extra_delay: int = 0
    """Extra measurement delay [steps of 1 ms] on top of the one sample of computation."""
    noise_std: float = 0.0
    """White angle noise [rad] before the encoders' rounding."""
    velocity_cutoff: float = VELOCITY_CUTOFF
    """[Hz]"""

    def __post_init__(self) -> None:
        if self.profile not in ("realistic", "ideal"):
            raise OptionError(f"unknown sensing {self.profile!r}; choose realistic or ideal")
        if self.profile == "ideal" and (self.extra_delay or self.noise_std):
            raise OptionError("ideal sensing has no delay or noise; use realistic")
        if self.extra_delay < 0 or not (self.noise_std >= 0) or not (self.velocity_cutoff > 0):
            raise OptionError("sensing extra_delay and noise_std must be >= 0, the velocity "
                              "cut-off > 0")

    def for_device(self, p: DeviceParams) -> SensorProfile:
        if self.profile == "ideal":
            return ideal_profile()
        return realistic_profile(p, self.extra_delay, self.noise_std, self.velocity_cutoff)


@njit(cache=True)
def _sense_kernel(
    step: int,
    theta: np.ndarray,
    dtheta: np.ndarray,
    tau_env: np.ndarray,
    noise: np.ndarray,
    quantum: np.ndarray,
    alpha: float,
    h: float,
    buf: np.ndarray,
    vel: np.ndarray,
    prev: np.ndarray,
    theta_out: np.ndarray,
    dtheta_out: np.ndarray,
    tau_env_out: np.ndarray,
) -> None:
    """One step of :class:`SensorChain` for (n_sim, k) angles (k = 3 per device).

    ``buf`` (n_sim, L, 3k) is a ring of readings (angles, true velocities, contact
    torques), L = delay + 1; the reading of ``delay`` steps ago comes out."""
    n_sim, k = theta.shape
    ring = buf.shape[1]
    slot = step % ring
    for a in range(n_sim):
        for j in range(k):
            x = theta[a, j] + noise[a, j]
            q = quantum[j]
            if q > 0.0:
                x = np.floor(x / q + 0.5) * q
            if step == 0:  # the ring starts full of the first reading
                for s in range(ring):
                    buf[a, s, j] = x
                    buf[a, s, k + j] = dtheta[a, j]
                    buf[a, s, 2 * k + j] = tau_env[a, j]
            buf[a, slot, j] = x
            buf[a, slot, k + j] = dtheta[a, j]
            buf[a, slot, 2 * k + j] = tau_env[a, j]
        out = (step + 1) % ring  # the oldest reading in the ring
        for j in range(k):
            x = buf[a, out, j]
            theta_out[a, j] = x
            tau_env_out[a, j] = buf[a, out, 2 * k + j]
            if alpha > 0.0:
                raw = (x - prev[a, j]) / h if step > 0 else 0.0
                vel[a, j] += alpha * (raw - vel[a, j])
                dtheta_out[a, j] = vel[a, j]
            else:
                dtheta_out[a, j] = buf[a, out, k + j]
            prev[a, j] = x


@njit(cache=True)
def sensor_chain_kernel(
    chain: SensorState, step: int, theta: np.ndarray, dtheta: np.ndarray, tau_env: np.ndarray
) -> None:
    """One step of a :class:`SensorChain` (its record ``chain``): the true angles [rad],
    rates [rad/s] and contact torques [N m] of ``step``, (n_sim, 3), in; the readings the
    controller acts on (``chain.theta``, ``chain.dtheta``, ``chain.tau_env``) out. The
    noise (L, n_sim, 3) holds one row per step, or one row of zeros."""
    noise = chain.noise[step if chain.noise.shape[0] > 1 else 0]
    _sense_kernel(step, theta, dtheta, tau_env, noise, chain.quantum, chain.alpha, chain.h,
                  chain.buf, chain.vel, chain.prev, chain.theta, chain.dtheta, chain.tau_env)


class SensorState(NamedTuple):
    """A device's sensor chain for ``n_sim`` simulations (:class:`SensorChain`)."""

    noise: np.ndarray
    """White angle noise [rad] per step, (n_steps, n_sim, 3), or (1, n_sim, 3) zeros."""
    quantum: np.ndarray
    """The encoders' angle per count [rad], (3,) (0: exact)."""
    alpha: float
    """The velocity filter's gain 1 - exp(-2 pi f_c h) (0: the true rates)."""
    h: float
    """The time step [s]."""
    buf: np.ndarray
    """The ring of readings (n_sim, delay + 1, 9): angles, true rates, contact torques."""
    vel: np.ndarray
    """The filtered velocity [rad/s], (n_sim, 3)."""
    prev: np.ndarray
    """The last reading's angles [rad], (n_sim, 3)."""
    theta: np.ndarray
    """The angles the controller reads [rad], (n_sim, 3)."""
    dtheta: np.ndarray
    """The rates the controller reads [rad/s], (n_sim, 3)."""
    tau_env: np.ndarray
    """The contact torques the controller reads [N m], (n_sim, 3)."""

    axes = {"noise": COLUMN, "quantum": SHARED, "alpha": SHARED, "h": SHARED, "buf": ROW,
            "vel": ROW, "prev": ROW, "theta": ROW, "dtheta": ROW, "tau_env": ROW}
    kernel = sensor_chain_kernel


class SensorChain:
    """Encoders, velocity estimate and delay for one device in a batch of ``n_sim``
    simulations. Allocation-free per step.

    The loop applies it between the physics and the controllers, per device and per step,
    for every simulation:

    * **encoders**: each joint angle is rounded to the device's encoder quantum
      :math:`q_j = r / L_j`, with :math:`r` the nominal position resolution at the tip and
      :math:`L_j` the joint's lever at the nominal pose (l1 for theta1 and theta2, l2 for
      theta3, the same levers as the torque limits); optional Gaussian angle noise is added
      before the rounding;
    * **velocity**: the backward difference of the quantised angles through a first-order
      low-pass filter of cut-off :math:`f_c`,
      :math:`v_k = v_{k-1} + \\alpha ((\\hat\\theta_k - \\hat\\theta_{k-1})/h - v_{k-1})`,
      :math:`\\alpha = 1 - e^{-2 \\pi f_c h}` -- the finite difference cascaded with a
      low-pass filter that haptic device drivers use (Chawda, Celik and O'Malley, "A method
      for selecting velocity filter cut-off frequency for maximizing impedance width
      performance in haptic interfaces", J. Dyn. Syst. Meas. Control 137(2), 2015);
    * **delay**: the controller acts on the readings of ``delay`` steps ago (one sample of
      computation delay, plus an optional extra measurement delay); the contact torques the
      renderer knows are read with the same delay;
    * **DAC**: the torque command is held for the step (MuJoCo's ``ctrl`` is a zero-order
      hold) and rounded to the amplifier's resolution, ``dac_bits`` over +- the peak torque
      (peak tip force x lever).

    ``theta``, ``dtheta`` (n_sim, 3) [rad, rad/s] and ``tau_env`` (n_sim, 3) [N m] are the
    readings the controller acts on after :meth:`read`."""

    def __init__(
        self,
        params: DeviceParams,
        profile: SensorProfile,
        n_sim: int,
        h: float,
        rng: list[np.random.Generator] | None = None,
        n_steps: int = 0,
        theta_out: np.ndarray | None = None,
    ) -> None:
        """``rng``: one generator per simulation (for the noise); ``n_steps``: the run's
        length; ``theta_out`` (n_sim, 3): where to write the sensed angles (a view into the
        loop's log row), or None for an array of the chain's own."""
        self.profile = profile
        self.quantum = encoder_quantum(params, profile)
        fc = profile.velocity_cutoff
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * fc * h) if fc > 0 else 0.0
        self.h = h
        self.buf = np.zeros((n_sim, profile.delay + 1, 9))
        self.vel = np.zeros((n_sim, 3))
        self.prev = np.zeros((n_sim, 3))
        self.theta = np.zeros((n_sim, 3)) if theta_out is None else theta_out
        self.dtheta = np.zeros((n_sim, 3))
        self.tau_env = np.zeros((n_sim, 3))
        # The noise is drawn up front, one generator per simulation, so a row's readings
        # do not depend on which other rows share the batch.
        if profile.noise_std > 0:
            if rng is None or len(rng) != n_sim:
                raise OptionError("sensor noise needs one random generator per simulation")
            self.noise = np.stack(
                [g.standard_normal((n_steps, 3)) * profile.noise_std for g in rng], axis=1
            )
        else:
            self.noise = np.zeros((1, n_sim, 3))
        self.state = SensorState(self.noise, self.quantum, float(self.alpha), float(h),
                                 self.buf, self.vel, self.prev, self.theta, self.dtheta,
                                 self.tau_env)
        """The chain's record (the same arrays), which the compiled loop steps."""

    def read(self, step: int, theta: np.ndarray, dtheta: np.ndarray, tau_env: np.ndarray) -> None:
        """Take the true state of ``step`` (n_sim, 3) and update the controller's readings
        (:func:`sensor_chain_kernel`)."""
        sensor_chain_kernel(self.state, step, theta, dtheta, tau_env)
