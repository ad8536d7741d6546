"""Device parameters: one frozen record per PHANToM model.

Everything the closed-form model (:mod:`telehaptic_mj.devices.closedform`) and the MJCF writer
(:mod:`telehaptic_mj.devices.mjcf`) know about a device lives here, in SI units.

The PHANToM 1.5 values are the thesis's Section 3.5 (eq. 3.29-3.75), with the BE centre
of mass ``l5`` of eq. (3.63) and the damping of eq. (3.124). The PHANToM Desktop values are
derived from them; ``assets/phantom_desktop.md`` states every step and assumption.

Segment naming follows the thesis (Figure 3.4):

* ``A``  forearm (tube from the elbow to the gimbal), orientation theta3;
* ``C``  coupler of length l1, parallel to the upper arm (orientation theta2);
* ``BE`` upper arm plus motor 2, pitches with theta2 about the shoulder;
* ``DF`` crank plus motor 3, pitches with theta3 about the shoulder;
* ``G``  the base, turning with theta1 about the vertical axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path

import numpy as np

GRAVITY = 9.81
"""Gravitational acceleration [m/s^2]; the world's gravity is (0, -GRAVITY, 0)."""


@dataclass(frozen=True)
class DeviceParams:
    """Geometry, inertia, damping and limits of one 3-DOF PHANToM.

    Lengths in [m], masses in [kg], inertias in [kg m^2] as (xx, yy, zz) in the segment's
    frame, which is parallel to the world frame at theta = 0. ``inertia_be`` and
    ``inertia_df`` are about the shoulder pivot (those segments do not translate);
    ``inertia_a`` and ``inertia_c`` are about their centres of mass (thesis, Section 3.5).
    """

    name: str
    mjcf: str
    """File name of the device's MJCF inside ``assets/``."""
    l1: float
    """Upper arm (shoulder to elbow) [m]."""
    l2: float
    """Forearm (elbow to gimbal) [m]."""
    l3: float
    """Parallelogram short side: crank length, and how far beyond the elbow the coupler
    joins the forearm [m]."""
    l5: float
    """BE centre of mass along the upper arm (negative: behind the shoulder) [m]."""
    l6: float
    """DF centre of mass, on the side of the shoulder opposite the forearm [m]."""
    m_a: float
    m_c: float
    m_be: float
    m_df: float
    inertia_a: tuple[float, float, float]
    inertia_c: tuple[float, float, float]
    inertia_be: tuple[float, float, float]
    inertia_df: tuple[float, float, float]
    inertia_base_yy: float
    damping: tuple[float, float, float]
    """Viscous joint damping K1, K2, K3 [N m s/rad] (thesis eq. 3.124)."""
    torque_limit: tuple[float, float, float]
    """Continuous motor torque per joint [N m]: the continuous tip force times each joint's
    lever at the nominal pose (asset READMEs). Motors and controllers saturate here."""
    peak_force: float
    """Published peak tip force [N]."""
    continuous_force: float
    """Published continuous tip force [N]."""
    theta1_range: tuple[float, float]
    """Base rotation limits [rad]."""
    theta2_range: tuple[float, float]
    theta3_range: tuple[float, float]
    elbow_range: tuple[float, float]
    """Limits of theta3 - theta2 [rad] (published: -65 deg .. +55 deg)."""
    min_radius: float = 0.04
    """Smallest horizontal distance of the tip from the theta1 axis [m],
    l1 cos(theta2) + l2 sin(theta3): the stylus cannot pass through the base, and the
    IK (3.11) picks theta1 by assuming the tip is in front of the axis."""
    max_stiffness: float = 1860.0
    """Largest stiffness [N/m] the device renders stably at its tip, 1.86 N/mm (thesis
    Section 4.6, "the actual system"; the PHANToM Desktop's published figure): the budget
    a controller's rendered stiffness (:mod:`telehaptic_mj.experiments.probe`) is held to."""
    gravity: float = GRAVITY
    source: str = field(default="", compare=False)

    @property
    def damping_array(self) -> np.ndarray:
        """K1, K2, K3 as an array of shape (3,) [N m s/rad]."""
        return np.asarray(self.damping, dtype=float)

    @property
    def torque_limit_array(self) -> np.ndarray:
        """Torque limits as an array of shape (3,) [N m]."""
        return np.asarray(self.torque_limit, dtype=float)

    def mjcf_path(self) -> Path:
        """Path of this device's MJCF file inside the installed assets."""
        return asset_path(self.mjcf)

    def in_limits(self, theta: np.ndarray) -> np.ndarray:
        """Whether joint angles of shape (..., 3) lie inside every joint limit."""
        theta = np.asarray(theta, dtype=float)
        t1, t2, t3 = theta[..., 0], theta[..., 1], theta[..., 2]
        rel = t3 - t2
        return (
            (self.theta1_range[0] <= t1) & (t1 <= self.theta1_range[1])
            & (self.theta2_range[0] <= t2) & (t2 <= self.theta2_range[1])
            & (self.theta3_range[0] <= t3) & (t3 <= self.theta3_range[1])
            & (self.elbow_range[0] <= rel) & (rel <= self.elbow_range[1])
            & (self.l1 * np.cos(t2) + self.l2 * np.sin(t3) >= self.min_radius)
        )

    def sample_in_limits(self, rng: np.random.Generator, n: int, margin: float = 0.0) -> np.ndarray:
        """``n`` random joint configurations inside the limits, shape (n, 3) [rad].

        ``margin`` [rad] keeps every sample that far from each limit.
        """
        out = np.empty((0, 3))
        lo = np.array([self.theta1_range[0], self.theta2_range[0], self.theta3_range[0]]) + margin
        hi = np.array([self.theta1_range[1], self.theta2_range[1], self.theta3_range[1]]) - margin
        while out.shape[0] < n:
            cand = rng.uniform(lo, hi, size=(4 * n, 3))
            rel = cand[:, 2] - cand[:, 1]
            ok = (self.elbow_range[0] + margin <= rel) & (rel <= self.elbow_range[1] - margin)
            ok &= self.in_limits(cand)
            out = np.concatenate([out, cand[ok]])
        return out[:n]


def asset_path(name: str) -> Path:
    """Absolute path of a file shipped in the package's ``assets`` folder.

    Installed, the assets are the package ``telehaptic_mj.assets`` (pyproject maps the
    repository's top-level ``assets/`` there). Imported from a source tree without an
    install (``python -m telehaptic_mj`` in a clone), that package does not exist and the
    repository's ``assets/`` beside the package is used.
    """
    try:
        root = resources.files("telehaptic_mj.assets")
    except ModuleNotFoundError:
        return Path(__file__).resolve().parents[2] / "assets" / name
    return Path(str(root.joinpath(name)))


_DEG = math.pi / 180.0

# Published limits of the parallelogram (SensAble's specifications): theta2 - theta3 <= 65 deg,
# theta3 - theta2 <= 55 deg; theta1 within +-90 deg. The single-joint ranges of theta2 and
# theta3 are not published: they are assumed stops wide enough for the thesis's curves
# (see assets/phantom15.md).
_ELBOW = (-65.0 * _DEG, 55.0 * _DEG)

PHANTOM_15 = DeviceParams(
    name="PHANToM 1.5",
    mjcf="phantom15.xml",
    l1=0.215,
    l2=0.170,
    l3=0.0325,
    l5=-0.0368,
    l6=0.0527,
    m_a=0.0202,
    m_c=0.0249,
    m_be=0.2359,
    m_df=0.1906,
    inertia_a=(0.4864e-4, 0.001843e-4, 0.4864e-4),
    inertia_c=(0.959e-4, 0.959e-4, 0.0051e-4),
    inertia_be=(11.09e-4, 10.06e-4, 0.591e-4),
    inertia_df=(7.11e-4, 0.629e-4, 6.246e-4),
    inertia_base_yy=11.87e-4,
    damping=(0.05, 0.001, 0.01),
    # Continuous force 1.4 N (thesis Section 4.6) times the lever of each joint at the
    # nominal pose: l1 for joints 1 and 2, l2 for joint 3. A run lasts 12 s, far longer
    # than the peak force (8.5 N) may be held.
    torque_limit=(1.4 * 0.215, 1.4 * 0.215, 1.4 * 0.170),
    peak_force=8.5,
    continuous_force=1.4,
    theta1_range=(-90.0 * _DEG, 90.0 * _DEG),
    theta2_range=(-50.0 * _DEG, 90.0 * _DEG),
    theta3_range=(-60.0 * _DEG, 100.0 * _DEG),
    elbow_range=_ELBOW,
    source="thesis Section 3.5, eq. (3.29)-(3.75), (3.124); l5 in N2 where (3.89) prints l3",
)


def _desktop_from_15(p: DeviceParams) -> DeviceParams:
    """Derive the PHANToM Desktop from the 1.5 (assets/phantom_desktop.md, step by step).

    Link lengths: the Desktop shares its 160 x 120 mm workspace face with the Omni, whose
    published links are l1 = l2 = 133.35 mm; the Desktop is taken to have the same links.
    Every other length scales with the upper arm, s = 133.35 / 215. Tubes keep their cross
    section (mass ~ s, transverse inertia ~ s^3, axial ~ s); the motor-bearing segments and
    the base scale geometrically (mass ~ s^3, inertia ~ s^5).
    """
    link = 0.13335
    s = link / p.l1
    sa = link / p.l2  # the forearm tube scales with its own length

    def tube(m: float, inertia: tuple[float, float, float], axial: int, k: float):
        scaled = tuple(i * (k if ax == axial else k**3) for ax, i in enumerate(inertia))
        return m * k, scaled

    m_a, i_a = tube(p.m_a, p.inertia_a, axial=1, k=sa)
    m_c, i_c = tube(p.m_c, p.inertia_c, axial=2, k=s)
    return replace(
        p,
        name="PHANToM Desktop",
        mjcf="phantom_desktop.xml",
        l1=link,
        l2=link,
        l3=p.l3 * s,
        min_radius=p.min_radius * s,
        l5=p.l5 * s,
        l6=p.l6 * s,
        m_a=m_a,
        m_c=m_c,
        m_be=p.m_be * s**3,
        m_df=p.m_df * s**3,
        inertia_a=i_a,
        inertia_c=i_c,
        inertia_be=tuple(i * s**5 for i in p.inertia_be),
        inertia_df=tuple(i * s**5 for i in p.inertia_df),
        inertia_base_yy=p.inertia_base_yy * s**5,
        # Damping scales with the inertia it acts on (same damping ratio): ~ s^5.
        damping=tuple(k * s**5 for k in p.damping),
        # Published continuous force 1.75 N times the lever of each joint (l1, l1, l2).
        torque_limit=(1.75 * link, 1.75 * link, 1.75 * link),
        peak_force=7.9,
        continuous_force=1.75,
        source="derived from the PHANToM 1.5, see assets/phantom_desktop.md",
    )


PHANTOM_DESKTOP = _desktop_from_15(PHANTOM_15)

DEVICES: dict[str, DeviceParams] = {"phantom15": PHANTOM_15, "desktop": PHANTOM_DESKTOP}
"""The devices by their short names (used on the command line)."""
