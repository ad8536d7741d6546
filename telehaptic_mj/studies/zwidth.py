"""The Z-width of a PHANToM: which virtual walls (K, B) it renders passively, stably or not.

* :class:`ZWidthSettings` — one device's grid of walls and how they are rendered;
* :func:`run_zwidth` — every grid point as one row of one MuJoCo C batch (a
  :class:`ZWidthResult`);
* :func:`tip_damping`, :func:`colgate_stiffness` — the device's physical damping at the tip
  and Colgate & Schenkel's passivity bound;
* :func:`boundary` — the measured passive / non-passive boundary along K, per B;
  :func:`summary` — the numbers a person reads; :func:`quantum_energy` — the rounding's
  own energy, the tolerance of a quantised wall;
* :data:`SENSINGS` — realistic, unquantised, ideal;
* :data:`PASSIVE`, :data:`STABLE`, :data:`UNSTABLE`, :data:`CLASSES` — the classes.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np
import numpy.typing as npt

from telehaptic_mj.backend.cbatch import CBatch, new_warnings, warning_totals, warnings_changed
from telehaptic_mj.control.sensing import (
    SensorChain,
    SensorProfile,
    ideal_profile,
    joint_friction,
    realistic_profile,
    torque_quantum,
)
from telehaptic_mj.devices import closedform
from telehaptic_mj.devices.mjcf import hinge_angles
from telehaptic_mj.devices.params import DEVICES, DeviceParams
from telehaptic_mj.errors import OptionError
from telehaptic_mj.studies.wall import physics_kernel, wall_kernel
from telehaptic_mj.world.hands import HandImpedance

SENSINGS = ("realistic", "unquantised", "ideal")
"""How the wall sees the device (:attr:`ZWidthSettings.sensing`)."""
PASSIVE, STABLE, UNSTABLE = 0, 1, 2
CLASSES = ("passive", "stable", "unstable")
"""Class names by code."""

PUSHES: dict[str, tuple[float, float, float]] = {
    "+x": (1.0, 0.0, 0.0), "-x": (-1.0, 0.0, 0.0),
    "+y": (0.0, 1.0, 0.0), "-y": (0.0, -1.0, 0.0),
    "+z": (0.0, 0.0, 1.0), "-z": (0.0, 0.0, -1.0),
}
"""Directions the hand may push the tip into the wall, world frame (y up, z toward the
user): "-z" presses away from the user into a wall in front of the tip."""

PUSH_FORCE = 0.5
"""[N] The hand's constant push into the wall: about a third of the continuous force of
both devices (1.4 N, 1.75 N), so the overshoot of the first contact (up to twice the push)
stays below the motors' saturation and the wall is rendered linearly."""

ENERGY_TOLERANCE = 0.05
"""The passivity tolerance as a fraction of what the device's own damping dissipated: the
generated energy may reach 5 % of it. A wall with K T / 2 = b (1 + x) generates x times
the damping's dissipation along the same motion (the energy balance in
:func:`run_zwidth`), so at exact sensing the measured boundary lies at most 5 % above
Colgate & Schenkel's. The margin leaves room for the encoders' and the DAC's rounding,
which do bounded work of either sign (:func:`quantum_energy`), while the generation of a
wall past the bound grows with its distance from it."""
ENERGY_FLOOR = 1e-9
"""[J] Generated energy below which an exactly sensed row counts as passive whatever its
damping did: headroom for rounding in sums of ~1e-4 J over thousands of steps."""


def quantum_energy(s: ZWidthSettings, k_wall: np.ndarray, travel: np.ndarray) -> np.ndarray:
    """[J] per wall (n,): the rounding's own energy, which a quantised wall may add and take
    back at any moment without being active; :data:`ENERGY_FLOOR` at least.

    Each rounding errs by at most half its quantum and its error repeats with the quantum,
    so its work has the scale of that error over one quantum's distance: the encoders'
    K q / 2 over one count q (q the tip resolution), the DAC's f_q / 2 over the distance
    f_q / K the wall's force takes to cross one of its steps (f_q the DAC's quantum at the
    tip), or over the whole ``travel`` [m] (n,) of the tip if that is shorter:
    K q^2 / 2 + f_q min(f_q / K, travel) / 2. Early in a transient the damping has
    dissipated almost nothing while the rounding's work is already of this size: without
    it the tolerance would judge the rounding, not the wall."""
    prof = s.profile()
    q = prof.position_resolution
    k = np.asarray(k_wall, float)
    f_q = 2.0 * s.params.peak_force / 2.0**prof.dac_bits if prof.dac_bits else 0.0
    span = np.minimum(np.divide(f_q, k, out=np.full(k.shape, np.inf), where=k > 0),
                      np.asarray(travel, float))
    return np.maximum(0.5 * k * q * q + 0.5 * f_q * span, ENERGY_FLOOR)


EARLY = 0.5
"""[s] The first window after the push starts (the contact's transient)."""
LATE = 0.5
"""[s] The last window of the run."""
SUSTAINED_RATIO = 0.05
"""Largest RMS normal tip speed in the last window, relative to the first, of a motion that
decays: a transient that falls to 5 % over the run (at the 2 s default, an e-fold per
0.5 s or faster) counts as decaying; slower, or growing, counts as a sustained
oscillation."""
MAX_INSIDE = 0.010
"""[m] A tip 10 mm inside the wall has gone through it (the walls here hold it to
0.5 N / K + the overshoot: 4 mm at 135 N/m of hand and no wall)."""
MAX_OUTSIDE = 0.002
"""[m] A tip 2 mm outside the wall it is pushed into has been thrown off it."""
MAX_JOINT_SPEED = 50.0
"""[rad/s] A joint this fast moves the tip at ~10 m/s: nothing a hand holds gets there."""
MIN_DURATION = 2.0
"""[s] The shortest run: the two windows 1 s apart, so that a stable wall's transient, which
decays at the rate of the hand's and the device's damping over their mass (~3 /s for the
PHANToM 1.5 along z without friction), falls below :data:`SUSTAINED_RATIO` between them
(to ~1 %)."""
MAX_POINTS = 20000
"""Most grid points per device and run (each row of the batch holds one MjData)."""

_FLAG_NAMES = ("", "not finite", "joint speed", "through the wall", "off the wall", "MuJoCo")


@dataclass(frozen=True)
class ZWidthSettings:
    """One device's grid of virtual walls and how they are rendered (SI units).

    The tip starts at rest at the probe pose ``theta0`` (0: the nominal pose, tip at the
    origin), on the wall's surface; the hand pushes it along ``push`` into the wall.
    """

    device: str = "phantom15"
    """A key of :data:`telehaptic_mj.devices.params.DEVICES`."""
    stiffness: tuple[float, ...] = (500.0,)
    """Wall stiffnesses K [N/m]."""
    damping: tuple[float, ...] = (0.0,)
    """Wall dampings B [N s/m] (negative allowed: Colgate & Schenkel's bound uses |B|)."""
    rate: float = 1000.0
    """The servo rate 1/T [Hz]: 1000 / rate whole physics steps of 1 ms per sample below
    1 kHz, one physics step of T at 1 kHz and above."""
    delay: float = 0.0
    """[s] Extra measurement delay on top of the one sample of computation (realistic
    sensing only); a whole number of samples."""
    duration: float = 2.0
    """[s] Length of each run."""
    sensing: str = "realistic"
    """"realistic" (the device's encoders, 20 Hz filtered-difference velocity, one sample
    of delay, 12-bit DAC, back-drive friction), "unquantised" (realistic without the
    encoders' and the DAC's rounding: exact angles and torques, the rest kept) or "ideal"
    (exact angles, no delay, exact torques, no friction; the velocity the backward
    difference of the exact angles)."""
    push_direction: str = "-z"
    """A key of :data:`PUSHES`."""
    push: float = PUSH_FORCE
    """[N] The hand's constant push into the wall."""
    hand: HandImpedance = field(default_factory=HandImpedance)
    """The hand's mass (welded to the stylus), stiffness and damping (to its intent)."""
    theta0: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """[rad] The probe pose."""

    def __post_init__(self) -> None:
        if self.device not in DEVICES:
            raise OptionError(f"unknown device {self.device!r}; choose from {', '.join(DEVICES)}")
        if self.sensing not in SENSINGS:
            raise OptionError(f"unknown sensing {self.sensing!r}; choose from "
                              f"{', '.join(SENSINGS)}")
        if self.push_direction not in PUSHES:
            raise OptionError(f"unknown push direction {self.push_direction!r}; choose from "
                              f"{', '.join(PUSHES)}")
        k, b = np.asarray(self.stiffness, float), np.asarray(self.damping, float)
        if k.size == 0 or b.size == 0 or k.size * b.size > MAX_POINTS:
            raise OptionError(f"the grid needs 1 to {MAX_POINTS} points, got {k.size} x {b.size}")
        if not (np.isfinite(k).all() and (k >= 0).all() and np.isfinite(b).all()):
            raise OptionError("wall stiffnesses must be finite and >= 0, dampings finite")
        if not (math.isfinite(self.rate) and 0 < self.rate <= 20000):
            raise OptionError(f"rate must be in (0, 20000] Hz, got {self.rate!r}")
        if self.rate < 1000 and abs(1000 / self.rate - round(1000 / self.rate)) > 1e-9:
            raise OptionError(f"a rate below 1000 Hz must divide 1000 Hz (a whole number of "
                              f"1 ms physics steps per sample), got {self.rate:g}")
        if not (math.isfinite(self.delay) and self.delay >= 0):
            raise OptionError(f"delay must be >= 0 s, got {self.delay!r}")
        samples = self.delay * self.rate
        if abs(samples - round(samples)) > 1e-6:
            raise OptionError(f"delay {1e3 * self.delay:g} ms is not a whole number of "
                              f"samples of {1e3 / self.rate:g} ms")
        if self.delay > 0 and self.sensing == "ideal":
            raise OptionError("ideal sensing has no delay; use realistic")
        if not (math.isfinite(self.duration) and MIN_DURATION <= self.duration <= 60.0):
            raise OptionError(f"duration must be in [{MIN_DURATION:g}, 60] s, got "
                              f"{self.duration!r}")
        if not (math.isfinite(self.push) and self.push > 0):
            raise OptionError(f"push must be > 0 N, got {self.push!r}")

    @property
    def params(self) -> DeviceParams:
        return DEVICES[self.device]

    @property
    def period(self) -> float:
        """The sample period T [s]."""
        return 1.0 / self.rate

    @property
    def physics_step(self) -> float:
        """[s] 1 ms below 1 kHz, T above."""
        return min(0.001, self.period)

    @property
    def hold_steps(self) -> int:
        """Physics steps per sample (the zero-order hold)."""
        return max(int(round(self.period / self.physics_step)), 1)

    @property
    def delay_samples(self) -> int:
        """The readings' total age [samples]: 1 + the extra delay (realistic), 0 (ideal)."""
        if self.sensing == "ideal":
            return 0
        return 1 + int(round(self.delay * self.rate))

    def profile(self) -> SensorProfile:
        if self.sensing == "ideal":
            return ideal_profile()
        prof = realistic_profile(self.params, self.delay_samples - 1)
        if self.sensing == "unquantised":
            return dataclasses.replace(prof, name="unquantised", position_resolution=0.0,
                                       dac_bits=0)
        return prof

    @property
    def normal(self) -> np.ndarray:
        """Unit vector into the wall (the push's direction), (3,)."""
        return np.asarray(PUSHES[self.push_direction], dtype=float)


def tip_damping(p: DeviceParams, theta: np.ndarray, direction: np.ndarray) -> float:
    """The device's physical damping at the tip along ``direction`` (3,) [N s/m].

    The joints' viscous damping C = diag(K1, K2, K3) seen at the tip is
    B_tip = J^-T C J^-1 (J = dp/dtheta at ``theta`` (3,)): a tip velocity v costs
    v^T B_tip v of power. ``b = n^T B_tip n`` for the unit direction n.
    """
    jinv = np.linalg.inv(closedform.jac_tip(p, np.asarray(theta, float)))
    b_tip = jinv.T @ np.diag(p.damping_array) @ jinv
    n = np.asarray(direction, float) / np.linalg.norm(direction)
    return float(n @ b_tip @ n)


def colgate_stiffness(b: float, period: float, damping: npt.ArrayLike = 0.0,
                      delay: float = 0.0) -> np.ndarray:
    """The largest passive wall stiffness [N/m] of Colgate & Schenkel's condition
    b > K T / 2 + |B| (``b``, ``damping`` B [N s/m], ``period`` T [s]):
    K* = 2 (b - |B|) / T, 0 where |B| >= b.

    ``delay`` t_d [s] (readings older than the sample): the held force then lags the
    position by T / 2 + t_d on average, which at low frequency is a negative damping
    K (T / 2 + t_d): K* = (b - |B|) / (T / 2 + t_d). This extension is first order in
    omega t_d; it is the bound this project compares with at realistic sensing, beside the
    plain one.
    """
    excess = np.maximum(float(b) - np.abs(np.asarray(damping, float)), 0.0)
    return excess / (0.5 * period + delay)


@dataclass
class ZWidthResult:
    """Every grid point of one device, rows in the order (B outer, K inner)."""

    settings: ZWidthSettings
    stiffness: np.ndarray
    """K [N/m] per row (n,)."""
    damping: np.ndarray
    """B [N s/m] per row (n,)."""
    classes: np.ndarray
    """(n,) int: :data:`PASSIVE`, :data:`STABLE`, :data:`UNSTABLE`."""
    generated: np.ndarray
    """(n,) [J] the largest energy the wall generated beyond its storage and the damping's
    dissipation, less :data:`ENERGY_TOLERANCE` x that dissipation (passive: <= the floor)."""
    work: np.ndarray
    """(n,) [J] the wall's work on the device over the run, sum tau_wall . dtheta."""
    dissipated: np.ndarray
    """(n,) [J] what the device's viscous damping dissipated over the run."""
    absorbed: np.ndarray
    """(n,) [J] the most energy the wall held at once."""
    speed_ratio: np.ndarray
    """(n,) RMS normal tip speed, last window over first."""
    penetration: np.ndarray
    """(n, 2) [m] the least and largest true penetration."""
    flags: np.ndarray
    """(n,) int: why a row was stopped (0 none; :attr:`flag_names`)."""
    tip_damping: float
    """b [N s/m] along the push at the probe pose (:func:`tip_damping`)."""
    wall_time: float
    """[s] The batch's stepping, from the first step."""
    steps: int
    """Physics steps per row."""
    trace: np.ndarray | None = None
    """(steps, n) true penetration [m] per physics step, when asked for."""

    flag_names = _FLAG_NAMES

    @property
    def n(self) -> int:
        return int(self.stiffness.size)

    def colgate(self, delayed: bool = False) -> np.ndarray:
        """Colgate & Schenkel's K* [N/m] per row's B (``delayed``: with the sensing's
        delay, :func:`colgate_stiffness`)."""
        s = self.settings
        t_d = s.delay_samples * s.period if delayed else 0.0
        return colgate_stiffness(self.tip_damping, s.period, self.damping, t_d)

    def grid(self, values: np.ndarray) -> np.ndarray:
        """Per-row ``values`` as (n_B, n_K)."""
        s = self.settings
        return np.asarray(values).reshape(len(s.damping), len(s.stiffness))


def _build_model(s: ZWidthSettings) -> tuple[mujoco.MjModel, int, int]:
    """The device alone with the hand's mass welded at the tip (carried by the arm,
    ``gravcomp``, as the scene's), at the physics step; returns (model, tip site, hand
    body)."""
    p = s.params
    spec = mujoco.MjSpec.from_file(str(p.mjcf_path()))
    spec.option.timestep = s.physics_step
    forearm = spec.body("forearm_link")
    forearm.add_body(name="hand", pos=[0.0, -p.l2, 0.0], gravcomp=1.0, mass=s.hand.mass,
                     inertia=[1e-5] * 3, explicitinertial=True)
    model = spec.compile()
    dofs = np.array([model.joint(f"theta{i}").dofadr[0] for i in (1, 2, 3)])
    model.dof_frictionloss[dofs] = joint_friction(p, s.profile())
    return model, model.site("tip").id, model.body("hand").id


def run_zwidth(
    s: ZWidthSettings,
    nthread: int = 0,
    progress: Callable[[int, int], None] | None = None,
    record: bool = False,
) -> ZWidthResult:
    """Render every wall of the grid on the device, one row of one MuJoCo C batch
    (:class:`telehaptic_mj.backend.cbatch.CBatch`) each.

    Per servo sample (period T): the sensor chain
    (:class:`telehaptic_mj.control.sensing.SensorChain`) reads the true angles and rates,
    the wall's force comes from the sensed position and estimated rate and goes to the
    motors as tau = J^T F with the gravity compensation, saturated and rounded by the DAC
    (:func:`telehaptic_mj.studies.wall.wall_kernel`), held for the sample; the physics
    steps under it with the hand pushing (:func:`telehaptic_mj.studies.wall.physics_kernel`).
    No MuJoCo contact is involved: the implicit contact solve would be stable for any K and
    B.

    Energy balance of the wall's port, over the run: with F_k held over each step and the
    true normal motion d, W = sum F_k . dx, and for a spring inside the wall
    W + K d_n^2 / 2 = K/2 sum (d_{k+1} - d_k)^2 exactly (the zero-order hold's energy,
    ~ (K T / 2) sum v^2 T), while the damping dissipates D ~ b sum v^2 T along the same
    motion: G = W + K d^2/2 - D <= 0 is Colgate & Schenkel's b >= K T / 2 on the motion
    the run makes. A row is

    * **unstable** if it was stopped (not finite, a joint over
      :data:`MAX_JOINT_SPEED`, the tip :data:`MAX_INSIDE` through or :data:`MAX_OUTSIDE`
      off the wall) or its motion does not decay (RMS normal speed of the last
      :data:`LATE` over the first :data:`EARLY` >= :data:`SUSTAINED_RATIO`);
    * else **passive** if G never exceeded :data:`ENERGY_TOLERANCE` x D +
      :func:`quantum_energy` at any step;
    * else **stable**.

    ``record``: keep the true penetration per physics step (tests).
    """
    p = s.params
    prof = s.profile()
    kk, bb = np.meshgrid(np.asarray(s.stiffness, float), np.asarray(s.damping, float))
    k_wall = np.ascontiguousarray(kk.ravel())
    b_wall = np.ascontiguousarray(bb.ravel())
    n = k_wall.size
    model, tip, hand = _build_model(s)
    h = s.physics_step
    hold = s.hold_steps
    samples = int(round(s.duration * s.rate))
    steps = samples * hold

    batch = CBatch(model, n, nthread)
    qpos = batch.bind("qpos")
    qvel = batch.bind("qvel")
    ctrl = batch.bind("ctrl")
    xfrc = batch.bind("xfrc_applied")
    site_xpos = batch.bind("site_xpos")
    qpos[:] = hinge_angles(np.asarray(s.theta0, float))
    qvel[:] = 0.0
    stage_vel = mujoco.mjtStage.mjSTAGE_VEL.value
    batch.forward(stage_vel)
    warned = warning_totals(batch.warnings)  # MuJoCo's warnings so far, per row

    joints = [model.joint(f"theta{i}") for i in (1, 2, 3)]
    theta_q = np.array([j.qposadr[0] for j in joints])
    theta_v = np.array([j.dofadr[0] for j in joints])
    act = np.array([model.actuator(f"theta{i}_motor").id for i in (1, 2, 3)])
    damping = np.ascontiguousarray(model.dof_damping, dtype=float)
    normal = s.normal
    origin = np.ascontiguousarray(site_xpos[0, tip], dtype=float).copy()
    limit = p.torque_limit_array
    quantum = torque_quantum(p, prof)
    c2, c3 = closedform.gravity_coefficients(p)

    chain = SensorChain(p, prof, n, s.period)
    if s.sensing == "ideal":
        # Colgate & Schenkel's wall: exact angles, no delay, the velocity the backward
        # difference (1 - z^-1) / T of the exact angles (alpha = 1 passes it unfiltered).
        chain.alpha = 1.0
    theta = np.empty((n, 3))
    dtheta = np.empty((n, 3))
    zeros = np.zeros((n, 3))
    theta_prev = np.ascontiguousarray(qpos[:, theta_q])
    tip_prev = np.ascontiguousarray(site_xpos[:, tip]).copy()
    tau_wall = np.zeros((n, 3))
    acc = np.zeros((n, 9))
    flag = np.zeros(n, dtype=np.int64)
    off = np.zeros(n, dtype=np.bool_)
    trace = np.empty((steps, n)) if record else None
    early_steps = int(round(EARLY / h))
    late_from = steps - int(round(LATE / h))
    hand_k, hand_b = s.hand.stiffness, s.hand.damping
    # The hand's force on the first step: the push alone (the tip starts at rest on the
    # surface).
    xfrc[:, hand, :3] = s.push * normal

    every = max(samples // 100, 1)
    t0 = time.perf_counter()
    step = 0
    for k in range(samples):
        np.take(qpos, theta_q, axis=1, out=theta)
        np.take(qvel, theta_v, axis=1, out=dtheta)
        chain.read(k, theta, dtheta, zeros)
        wall_kernel(p.l1, p.l2, c2, c3, normal, origin, k_wall, b_wall, off, limit, quantum,
                     chain.theta, chain.dtheta, act, ctrl, tau_wall)
        for _ in range(hold):
            if batch.step(stage_vel):
                _stop_failed_rows(batch, n, flag, off, qpos, qvel, s)
            # A warning (a bad qacc ...) is no error to the batch: MuJoCo resets the row to
            # the model's pose and steps on; such a row is unstable as surely.
            if warnings_changed(batch.warnings, warned):
                reset = np.zeros(n, dtype=bool)
                reset[[a for a, _ in new_warnings(batch.warnings, warned)]] = True
                _stop_failed_rows(batch, n, flag, off, qpos, qvel, s, reset)
            physics_kernel(step, h, early_steps, late_from, qpos, qvel, site_xpos, theta_q,
                            theta_v, tip, hand, damping, normal, origin, k_wall,
                            ENERGY_TOLERANCE, s.push, hand_k, hand_b, theta_prev, tip_prev,
                            tau_wall, acc, flag, off, xfrc)
            if trace is not None:
                trace[step] = (site_xpos[:, tip] - origin) @ normal
            step += 1
        if k == 0:
            t0 = time.perf_counter()  # after numba's first calls (compilation or cache load)
        if progress is not None and k % every == 0:
            progress(k, samples)
    wall = time.perf_counter() - t0
    if progress is not None:
        progress(samples, samples)

    early = np.sqrt(acc[:, 4] / max(early_steps, 1))
    late = np.sqrt(acc[:, 5] / max(steps - late_from, 1))
    ratio = np.divide(late, early, out=np.where(late > 0, np.inf, 0.0), where=early > 0)
    unstable = (flag != 0) | (ratio >= SUSTAINED_RATIO)
    passive = acc[:, 2] <= quantum_energy(s, k_wall, acc[:, 7] - acc[:, 6])
    classes = np.where(unstable, UNSTABLE, np.where(passive, PASSIVE, STABLE))
    return ZWidthResult(
        settings=s, stiffness=k_wall, damping=b_wall, classes=classes,
        generated=acc[:, 2].copy(), work=acc[:, 0].copy(), dissipated=acc[:, 1].copy(),
        absorbed=acc[:, 3].copy(),
        speed_ratio=ratio, penetration=acc[:, 6:8].copy(), flags=flag,
        tip_damping=tip_damping(p, np.asarray(s.theta0, float), normal),
        wall_time=wall, steps=steps, trace=trace,
    )


def _stop_failed_rows(batch: CBatch, n: int, flag: np.ndarray, off: np.ndarray,
                      qpos: np.ndarray, qvel: np.ndarray, s: ZWidthSettings,
                      warned: np.ndarray | None = None) -> None:
    """Rows MuJoCo refused to step (an error), or that it reset after a warning
    (``warned`` (n,) bool): flagged, their wall off, put back at the probe pose at rest so
    that the batch goes on."""
    failed = set(batch.failed().tolist())
    bad = [a for a in range(n) if a in failed or (warned is not None and warned[a])]
    for a in bad:
        if flag[a] == 0:
            flag[a] = 5
        off[a] = True
        qpos[a] = hinge_angles(np.asarray(s.theta0, float))
        qvel[a] = 0.0


def boundary(result: ZWidthResult) -> np.ndarray:
    """The measured passive / non-passive boundary stiffness [N/m] per B row, (n_B,).

    Along each row of B (K ascending), the midpoint between the last passive K before the
    first non-passive one and that one (geometric for a grid spaced evenly in log K,
    detected from the grid); NaN where the row's first K is already not passive, +inf
    where every K is passive."""
    s = result.settings
    ks = np.asarray(s.stiffness, float)
    order = np.argsort(ks)
    ks = ks[order]
    cls = result.grid(result.classes)[:, order]
    logspaced = ks.size > 2 and ks[0] > 0 and np.allclose(np.diff(np.log(ks)),
                                                            np.log(ks[1] / ks[0]))
    out = np.empty(cls.shape[0])
    for r, row in enumerate(cls):
        bad = np.flatnonzero(row != PASSIVE)
        if bad.size == 0:
            out[r] = np.inf
        elif bad[0] == 0:
            out[r] = np.nan
        else:
            lo, hi = ks[bad[0] - 1], ks[bad[0]]
            out[r] = math.sqrt(lo * hi) if logspaced else 0.5 * (lo + hi)
    return out


def summary(result: ZWidthResult) -> dict:
    """The numbers a person reads: counts per class, b, Colgate's K* and the measured
    boundary at the B row nearest 0, and the boundary along B."""
    s = result.settings
    bs = np.asarray(s.damping, float)
    meas = boundary(result)
    t_d = s.delay_samples * s.period
    k_plain = colgate_stiffness(result.tip_damping, s.period, bs)
    k_delay = colgate_stiffness(result.tip_damping, s.period, bs, t_d)
    i0 = int(np.argmin(np.abs(bs)))
    counts = {name: int((result.classes == c).sum()) for c, name in enumerate(CLASSES)}

    def ratio(a: float, b: float) -> float | None:
        return float(a / b) if b > 0 and math.isfinite(a) else None

    return {
        "device": s.params.name,
        "sensing": s.sensing,
        "rate_hz": s.rate,
        "delay_samples": s.delay_samples,
        "push_direction": s.push_direction,
        "push_n": s.push,
        "hand": {"mass_kg": s.hand.mass, "stiffness_n_per_m": s.hand.stiffness,
                 "damping_n_s_per_m": s.hand.damping},
        "points": result.n,
        "counts": counts,
        "tip_damping_n_s_per_m": result.tip_damping,
        "b_row_n_s_per_m": float(bs[i0]),
        "colgate_k_n_per_m": float(k_plain[i0]),
        "colgate_delayed_k_n_per_m": float(k_delay[i0]),
        "measured_k_n_per_m": float(meas[i0]),
        "ratio_to_colgate": ratio(meas[i0], k_plain[i0]),
        "ratio_to_colgate_delayed": ratio(meas[i0], k_delay[i0]),
        "along_b": [
            {"b": float(b), "measured_k": float(m), "colgate_k": float(c),
             "colgate_delayed_k": float(cd)}
            for b, m, c, cd in zip(bs, meas, k_plain, k_delay, strict=True)
        ],
        "wall_time_s": result.wall_time,
        "physics_steps_per_point": result.steps,
    }


def axis_values(lo: float, hi: float, n: int, log: bool) -> tuple[float, ...]:
    """``n`` grid values from ``lo`` to ``hi``, evenly spaced (in log if ``log``)."""
    if n == 1:
        return (float(lo),)
    vals = np.geomspace(lo, hi, n) if log else np.linspace(lo, hi, n)
    return tuple(float(v) for v in vals)

