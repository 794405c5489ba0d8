"""The one table of signal and system names shared by every block (``docs/design.md`` §4)."""

from __future__ import annotations

__all__ = ["SIGNALS", "SIZES", "ESTIMATES", "SYSTEMS", "MODELS", "labels"]

#: Robot models: ``kinematic`` (``dq = J^-1 u``) or ``dynamic`` (rigid body under a joint loop).
MODELS = ("kinematic", "dynamic")

#: Signal name -> (meaning, unit).  Every block names its ports from here.
SIGNALS: dict[str, tuple[str, str]] = {
    "q": ("joint angles", "rad"),
    "dq": ("joint velocities", "rad/s"),
    "xs": ("measured screen position of the end point", "px"),
    "xm": (
        "the image point as a sampled camera delivers it: noisy, rounded, late; NaN in "
        "results where a frame was lost (0 inside the loop)",
        "px",
    ),
    "frame": ("1 where a sampled camera's frame arrived, 0 where it was lost", "1"),
    "noise": ("disturbance or pixel noise added to the measured position", "px"),
    "drop": ("1 where a sampled camera loses the frame, 2 where it cannot measure it", "1"),
    "xsd": ("desired screen trajectory", "px"),
    "dxsd": ("derivative of the desired screen trajectory", "px/s"),
    "xi": ("estimate of xi = alpha exp(j theta), (real, imaginary)", "px/m"),
    "jac": (
        "estimate of the image Jacobian J, d xs/dt = J vel, by rows (J00, J01, J10, J11); "
        "put out only by an estimator that estimates the whole matrix",
        "px/m",
    ),
    "u": ("Cartesian velocity command, robot frame", "m/s"),
    "vel": ("measured end-point velocity J(q) dq", "m/s"),
    "dqd": ("desired joint velocity J(q)^-1 u", "rad/s"),
    "tau": ("joint torques", "N m"),
}

#: Sizes of the signals that are not one per joint (``q``, ``dq``, ``dqd``, ``tau``) or pairs.
SIZES: dict[str, int] = {"frame": 1, "drop": 1, "jac": 4}

#: The estimates an estimator can put out and a law can read: ``xi`` (every
#: estimator puts it out), and optionally the whole image Jacobian ``jac``.
ESTIMATES: tuple[str, ...] = ("xi", "jac")

#: System names used by the factories and the loop builders.
SYSTEMS: tuple[str, ...] = (
    "reference",
    "camera",
    "arm",
    "identifier",
    "controller",
    "joint_pd",
)


def labels(name: str, n: int) -> list[str]:
    """Return the element labels ``name[0] ... name[n-1]`` of a vector signal.

    Parameters
    ----------
    name : str
        A key of :data:`SIGNALS`.
    n : int
        Length of the vector.

    Examples
    --------
    >>> labels("xs", 2)
    ['xs[0]', 'xs[1]']
    """
    if name not in SIGNALS:
        raise ValueError(f"name: unknown signal {name!r}; known: {', '.join(SIGNALS)}")
    return [f"{name}[{i}]" for i in range(n)]
