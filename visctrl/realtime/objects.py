"""Per-frame objects of any registered estimator or law, for a robot's loop (``docs/realtime.md``).

:func:`for_estimator` and :func:`for_law` build the per-frame object of a
registry entry (:mod:`visctrl.registry`), a :class:`~visctrl.realtime.RegisteredEstimator` or a
:class:`~visctrl.realtime.RegisteredLaw`: its per-frame form where the entry has one (for the
windowed estimators :func:`visctrl.sampled_identifier`, exact for any
intervals between frames, as it keeps the time of the previous frame),
otherwise its continuous block with its inputs held over each frame of a
fixed period ``dt``, as in a sampled loop (:func:`visctrl.discretise`).

The built-in objects are these with their arguments named:

- :class:`AlgebraicIdentifier` (forms ``paper`` and ``double-integral``) and
  :class:`LeastSquares`, the windowed identifiers;
- :class:`GradientEstimator` and :class:`RLSEstimator`, the adaptive ones;
- :class:`PILaw`, the PI law of eq. (12) (``algebraic-pi``).
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from ..blocks.block import Block, as_system, block_of
from ..errors import brief as _brief
from ..errors import user_stacklevel
from ..registry.entries import get_estimator, get_law, pairs
from ..sampled.held import discretise, held_options
from ..sampled.latency import compensated
from ..scenario.bounds import held_substeps
from ..scenario.camera import CameraSpec
from ..scenario.checks import is_number
from ..scenario.sections import ControllerSpec, IdentifierSpec
from ..scenario.spec import Scenario
from .base import (
    FrameEstimator,
    FrameLaw,
    _is_zero,
    pair,
    period,
    prior_keys,
    prior_of,
    real,
    remember,
    spec_of,
    zero_xi,
)

__all__ = [
    "for_estimator",
    "for_law",
    "RegisteredEstimator",
    "RegisteredLaw",
    "AlgebraicIdentifier",
    "LeastSquares",
    "GradientEstimator",
    "RLSEstimator",
    "PILaw",
]

# The defaults are the scenario's (one place for them).
_ID = {f.name: f.default for f in dataclasses.fields(IdentifierSpec)}
_CAMERA = {f.name: f.default for f in dataclasses.fields(CameraSpec)}
_PRIOR = IdentifierSpec().prior

# A per-frame form with frames at arbitrary times compares times to within
# 1e-9 of its frame period: that of a 1 kHz camera (1e-12 s), where none is given.
_TIME_SCALE_RATE = 1000.0

#: States that hold the estimate of xi: they start at the prior as given, not
#: as the scenario's angle and magnitude round it.
_PRIOR_STATES = (("hold_0", "hold_1"), ("xi_0", "xi_1"), ("hold_xi_0", "hold_xi_1"))
_PRIOR_RENAMES = {"prior_alpha": "prior", "prior_theta_deg": "prior"}


def _spec_keys(keys: dict) -> None:
    # A number given as something else is a TypeError naming it (the scenario
    # would call it a bad value); an unknown key is one too.
    for name, value in keys.items():
        if name not in _ID or name in ("form", "prior_alpha", "prior_theta_deg"):
            raise TypeError(f"{name}: not a setting of an estimator (see IdentifierSpec)")
        if isinstance(_ID[name], float):
            real(name, value)


def estimator_block(
    form: str, dt: float | None, prior: complex, noise_px: float = 0.0, **keys
) -> tuple[Block, IdentifierSpec]:
    """The per-frame block of the estimator ``form`` and its settings.

    Its entry's per-frame form on a camera of period ``dt`` (a 1 kHz time
    scale where ``dt`` is not given), or its continuous block with the inputs
    held over ``dt``.  ``keys`` are :class:`~visctrl.IdentifierSpec` settings.
    """
    entry = get_estimator(form)
    prior = prior_of(prior)
    _spec_keys(keys)
    if dt is not None:
        dt = period(dt)
    spec = spec_of(lambda: IdentifierSpec(form=form, **keys, **prior_keys(prior)), _PRIOR_RENAMES)
    if entry.windowed and spec.reset != "never" and spec.reset_window <= spec.delta:
        # Restarted before it is delta old, a window never gives an estimate.
        raise ValueError(
            f"reset_window: {spec.reset_window!r} s leaves a window no time to give an "
            f"estimate; it must be longer than delta ({spec.delta!r} s) by a few frames"
        )
    made = dict(z_ref=(0.0, 0.0), velocity_signal="vel", name="identifier")
    if entry.frame is not None:
        rate = _TIME_SCALE_RATE if dt is None else 1.0 / dt
        camera = spec_of(lambda: CameraSpec(frame_rate=rate, noise_px=noise_px))
        block = block_of(as_system(entry.frame(spec, camera, **made)))
    else:
        if dt is None:
            raise TypeError(f"dt: the estimator {form!r} needs the frame period (s)")
        held_substeps(dt)  # counted before the frame's sub-steps are built
        sys = as_system(entry.factory(spec, **made))
        hold0 = np.zeros(sys.noutputs)
        hold0[:2] = prior.real, prior.imag
        block = discretise(block_of(sys), dt, **{**held_options(dt, prior), "hold0": hold0})
    return block, spec


def law_block(
    law: str,
    dt: float,
    scenario: Scenario | None = None,
    latency_frames: int | None = None,
    **keys,
) -> tuple[Block, Scenario]:
    """The per-frame block of the law ``law`` with a frame every ``dt`` s, and its scenario.

    ``keys`` are ``[controller]`` settings of ``scenario`` (default: the
    paper's), which gives the law the rest (the arm, the prior, the model);
    where its estimator does not put out what the law reads, one that does
    stands in (the identifier is not part of the law's block).  With
    ``latency_frames`` L > 0 (default: the scenario's ``camera.latency_frames``
    where its ``controller.latency_compensation`` is on, else 0) the law
    predicts the point now from a frame L frames late
    (:func:`visctrl.compensated`).
    """
    entry = get_law(law)
    dt = period(dt)
    known = {f.name for f in dataclasses.fields(ControllerSpec)} - {"law"}
    for name in keys:
        if name not in known:
            raise TypeError(f"{name}: not a setting of a law (see ControllerSpec)")
    base = Scenario.paper() if scenario is None else scenario
    if not isinstance(base, Scenario):
        raise TypeError(f"scenario: expected a visctrl.Scenario, got {_brief(base)}")
    sections = {"controller": {"law": law, **keys}}
    if not get_estimator(base.identifier.form).serves(entry) and pairs(entry):
        # The identifier is not the law's: a form that gives what it reads.
        sections["identifier"] = {"form": pairs(entry)[0].name}
    sc = spec_of(lambda: base.replace(**sections))
    if latency_frames is None:
        latency_frames = sc.camera.latency_frames if sc.controller.latency_compensation else 0
    if entry.frame is None:
        sys = as_system(entry.factory(sc))
        block = discretise(block_of(sys), dt, **held_options(dt))
    else:
        # The per-frame form is built for a sampled camera of that period.
        frames = max(1, round(sc.simulation.duration / dt))
        sampled = spec_of(
            lambda: sc.replace(
                camera={"frame_rate": 1.0 / dt}, simulation={"duration": frames * dt}
            )
        )
        block = block_of(as_system(entry.frame(sampled)))
    return compensated(block, latency_frames), sc


def _start_at_prior(block: Block, prior: complex) -> np.ndarray:
    x0 = block.x0.copy()
    for labels in _PRIOR_STATES:
        if all(s in block.states for s in labels):
            for label, value in zip(labels, (prior.real, prior.imag), strict=True):
                x0[block.states.index(label)] = value
    return x0


class RegisteredEstimator(FrameEstimator):
    """The per-frame object of any registered estimator (:func:`for_estimator`).

    Parameters
    ----------
    form : str
        The estimator's name (``[identifier] form``).
    dt : float, optional
        Frame period (s): frames come every ``dt``.  An estimator with a
        per-frame form of its own takes frames at any times and needs none.
    prior : complex
        The estimate before it has one (px/m).
    noise_px : float
        The measurement's standard deviation per axis (px), for a residual reset.
    z_ref : complex or pair, optional
        Constant taken off the measurements (px); by default the first frame
        that arrives.
    **keys
        Further settings of :class:`~visctrl.IdentifierSpec` (``t0``,
        ``delta``, ``gain``, ..., and ``params``, the estimator's own
        parameters, as ``[identifier.params]``).
    """

    @remember
    def __init__(
        self,
        form: str,
        dt: float | None = None,
        *,
        prior: complex = _PRIOR,
        noise_px: float = _CAMERA["noise_px"],
        z_ref=None,
        **keys,
    ):
        real("noise_px", noise_px)
        block, _ = estimator_block(form, dt, prior, noise_px, **keys)
        self.dt = dt if dt is None else period(dt)
        if get_estimator(form).frame is None:  # its block steps by dt a frame
            self._period = self.dt
        super().__init__(block, block.p_values, _start_at_prior(block, prior_of(prior)), z_ref)
        if keys.get("reset") == "residual" and noise_px == 0:
            # In a loop of its own a camera is a real one, and has noise.
            warnings.warn(
                "reset = 'residual' with noise_px = 0: its threshold is that of a noise-free "
                "camera (reset_threshold times 1e-3 px), which a real image's noise crosses "
                "at nearly every frame; give the camera's noise_px (px per axis)",
                RuntimeWarning,
                stacklevel=user_stacklevel(),
            )
        self.form = form


class RegisteredLaw(FrameLaw):
    """The per-frame object of any registered law (:func:`for_law`).

    Parameters
    ----------
    law : str
        The law's name (``[controller] law``).
    dt : float
        Frame period (s).
    scenario : Scenario, optional
        What else the law reads from a scenario (the arm, the prior, the
        robot model); default: the paper's.
    latency_frames : int, optional
        Frames a frame arrives late: with L > 0 the law predicts the point
        now (:func:`visctrl.compensated`) and reads ``vel`` (or
        ``position=``) last; default: the scenario's ``camera.latency_frames``
        where its ``controller.latency_compensation`` is on, else 0.
    **keys
        ``[controller]`` settings (``k1``, ``k0``, ..., and ``params``, the
        law's own parameters, as ``[controller.params]``).
    """

    @remember
    def __init__(
        self,
        law: str,
        dt: float,
        *,
        scenario: Scenario | None = None,
        latency_frames: int | None = None,
        **keys,
    ):
        block, sc = law_block(law, dt, scenario, latency_frames, **keys)
        self.dt = self._period = period(dt)
        super().__init__(block, block.p_values, block.x0, bumpless=sc.controller.bumpless)
        self.law = law


def for_estimator(form: str, dt: float | None = None, **keys) -> RegisteredEstimator:
    """The per-frame object of the registered estimator ``form``.

    Parameters
    ----------
    form : str
        A name of ``visctrl.registry.estimator_names()``.
    dt : float, optional
        Frame period (s), for an estimator without a per-frame form of its own.
    **keys
        As for :class:`~visctrl.realtime.RegisteredEstimator`.

    Examples
    --------
    >>> est = for_estimator("broyden", prior=-400)
    >>> est.update(0.0, 320 + 240j, 0j), est.jacobian.tolist() == [[-400, 0], [0, -400]]
    ((-400+0j), True)
    """
    return RegisteredEstimator(form, dt, **keys)


def for_law(law: str, dt: float, **keys) -> RegisteredLaw:
    """The per-frame object of the registered law ``law``.

    Parameters
    ----------
    law : str
        A name of ``visctrl.registry.law_names()``.
    dt : float
        Frame period (s).
    **keys
        As for :class:`~visctrl.realtime.RegisteredLaw`.

    Examples
    --------
    >>> law = for_law("broyden-pi", 0.001, k1=(10.0, 10.0))
    >>> law.inputs
    ('xsd', 'dxsd', 'jac')
    >>> law.update(0.0, 101 + 50j, 100 + 50j, 0j, [[-400, 0], [0, -400]])
    (0.025+0j)
    """
    return RegisteredLaw(law, dt, **keys)


# ----------------------------------------------------------------------------- built-in
class _Windowed(RegisteredEstimator):
    """A windowed identifier with its settings named (the scenario's order)."""

    def __init__(
        self,
        t0,
        delta,
        prior,
        form,
        guard,
        reset,
        reset_window,
        reset_threshold,
        noise_px,
        z_ref,
        excitation,
        reset_tolerance,
    ):
        super().__init__(
            form,
            prior=prior,
            noise_px=noise_px,
            z_ref=z_ref,
            t0=t0,
            delta=delta,
            guard=guard,
            reset=reset,
            reset_window=reset_window,
            reset_threshold=reset_threshold,
            excitation=excitation,
            reset_tolerance=reset_tolerance,
        )


class AlgebraicIdentifier(_Windowed):
    """The algebraic identifier of ``xi``, one frame at a time (paper §4).

    The exact discrete identifier of a sampled loop
    (:func:`visctrl.sampled_identifier`) with no latency: each frame
    is taken at the time given to :meth:`update`, with the velocity held since
    the previous one, so frames need not be evenly spaced.  Under a held
    velocity the end point moves linearly between frames and the estimate is
    exact to rounding from ``t0 + delta`` on.

    Parameters
    ----------
    t0 : float
        Start of the estimation (s).
    delta : float
        Length of the window (s) before the estimate replaces the prior.
    prior : complex
        The estimate before ``t0 + delta`` (px/m).
    form : {'paper', 'double-integral'}
        The paper's form or the double-integral one.
    guard : float
        The estimate is held while its denominator is below ``guard`` times
        its scale (0: no guard).
    reset : {'never', 'periodic', 'residual'}
        Restart the window every ``reset_window`` s, or when the frames miss
        the identified model by more than ``reset_threshold`` times the noise
        level for a few frames running (tested once a window is
        ``reset_window`` old and its own estimate is in use).  The last good
        estimate is held meanwhile (``reset_tolerance``).
    reset_window, reset_threshold : float
        See ``reset``.
    noise_px : float
        The measurement's standard deviation per axis (px), rounding
        included, for ``residual``: with 0 the threshold is that of a
        noise-free camera (``reset_threshold`` times 1e-3 px).
    z_ref : complex or pair, optional
        Constant taken off the measurements in the sums (px), for rounding;
        by default the first frame that arrives.
    excitation : float
        A window's estimate is used once the image has moved this many
        noise levels (``noise_px``) in it; the last good estimate (or the
        prior) is held until then, as while the arm rests.  0, or
        ``noise_px = 0``, switches it off.
    reset_tolerance : float
        After a reset or a :meth:`restart`, the new window's estimate is
        used once its predicted error under ``noise_px`` (the RMS of
        ``|xi_hat - xi|``) is below this fraction of the last good estimate,
        which is held until then.  0, or ``noise_px = 0``, switches it off.

    Examples
    --------
    >>> xi = -400 * complex(0.866, 0.5)  # px/m
    >>> ident = AlgebraicIdentifier(prior=-400)
    >>> w, v = 0j, 0.1 + 0.05j  # end point (m), held velocity (m/s)
    >>> for k in range(8):
    ...     t = 0.001 * k
    ...     xi_hat = ident.update(t, 320 + 240j + xi * w, v)
    ...     w += 0.001 * v
    >>> abs(xi_hat - xi) / abs(xi) < 1e-10
    True
    >>> xi_hat = ident.update(0.008, None, v)  # a lost frame: bridged
    >>> abs(xi_hat - xi) / abs(xi) < 1e-10, ident.frames_skipped
    (True, 1)
    """

    @remember
    def __init__(
        self,
        t0: float = _ID["t0"],
        delta: float = _ID["delta"],
        prior: complex = _PRIOR,
        form: str = _ID["form"],
        guard: float = _ID["guard"],
        reset: str = _ID["reset"],
        reset_window: float = _ID["reset_window"],
        reset_threshold: float = _ID["reset_threshold"],
        noise_px: float = _CAMERA["noise_px"],
        z_ref=None,
        excitation: float = _ID["excitation"],
        reset_tolerance: float = _ID["reset_tolerance"],
    ):
        if form not in ("paper", "double-integral"):
            raise ValueError(
                f"form: unknown value {form!r}; expected one of paper, double-integral "
                f"(LeastSquares, GradientEstimator and RLSEstimator are the other estimators)"
            )
        args = (guard, reset, reset_window, reset_threshold, noise_px, z_ref, excitation)
        args += (reset_tolerance,)
        super().__init__(t0, delta, prior, form, *args)


class LeastSquares(_Windowed):
    """Least squares of the frames on the integrated velocity, one frame at a time.

    The ``least-squares`` form of :func:`visctrl.sampled_identifier`:
    ``z = c + xi w`` fitted to the frames, ``w`` the end point's displacement
    under the held velocities; exact without noise from ``t0 + delta`` on,
    and the efficient estimator under white pixel noise.

    Parameters
    ----------
    t0, delta, prior, guard, reset, reset_window, reset_threshold, noise_px, z_ref, excitation
        As for :class:`AlgebraicIdentifier`.
    reset_tolerance : float
        As for :class:`AlgebraicIdentifier`.

    Examples
    --------
    >>> xi = -400 * complex(0.866, 0.5)
    >>> ls = LeastSquares(prior=-400)
    >>> w, v = 0j, 0.1 - 0.05j
    >>> for k in range(8):
    ...     xi_hat = ls.update(0.001 * k, 320 + 240j + xi * w, v)
    ...     w += 0.001 * v
    >>> abs(xi_hat - xi) / abs(xi) < 1e-10
    True
    """

    @remember
    def __init__(
        self,
        t0: float = _ID["t0"],
        delta: float = _ID["delta"],
        prior: complex = _PRIOR,
        guard: float = _ID["guard"],
        reset: str = _ID["reset"],
        reset_window: float = _ID["reset_window"],
        reset_threshold: float = _ID["reset_threshold"],
        noise_px: float = _CAMERA["noise_px"],
        z_ref=None,
        excitation: float = _ID["excitation"],
        reset_tolerance: float = _ID["reset_tolerance"],
    ):
        args = (guard, reset, reset_window, reset_threshold, noise_px, z_ref, excitation)
        args += (reset_tolerance,)
        super().__init__(t0, delta, prior, "least-squares", *args)


class GradientEstimator(RegisteredEstimator):
    """The normalized-gradient estimator of ``xi``, one frame of ``dt`` at a time.

    Its continuous block (:func:`visctrl.gradient_estimator`) with
    the frame's measurement and velocity held over the next ``dt``, integrated
    by RK4 (sub-steps of at most 1 ms), as in a sampled loop: frames are taken
    to come every ``dt``.  The estimate is held over a lost frame.

    Parameters
    ----------
    dt : float
        Frame period (s).
    t0 : float
        Start of the adaptation (s).
    prior : complex
        The initial estimate (px/m).
    filter_rate, gain, normalization : float
        The swapping filters' pole (1/s), the gradient's rate (1/s) and its
        normalization (m^2).
    z_ref : complex or pair, optional
        Constant taken off the measurements (px); by default the first frame
        that arrives, so that the filters start matched to it.

    Examples
    --------
    >>> est = GradientEstimator(0.001, prior=-400, gain=200.0)
    >>> est.update(0.0, (320.0, 240.0), (0.0, 0.0))
    (-400+0j)
    >>> est.dt, est.frames
    (0.001, 1)
    """

    @remember
    def __init__(
        self,
        dt: float,
        t0: float = _ID["t0"],
        prior: complex = _PRIOR,
        filter_rate: float = _ID["filter_rate"],
        gain: float = _ID["gain"],
        normalization: float = _ID["normalization"],
        z_ref=None,
    ):
        super().__init__(
            "gradient",
            period(dt),
            prior=prior,
            z_ref=z_ref,
            t0=t0,
            filter_rate=filter_rate,
            gain=gain,
            normalization=normalization,
        )


class RLSEstimator(RegisteredEstimator):
    """Recursive least squares with forgetting, one frame of ``dt`` at a time.

    Its continuous block (:func:`visctrl.rls_estimator`) with the
    inputs held over each frame, like :class:`GradientEstimator`.

    Parameters
    ----------
    dt : float
        Frame period (s).
    t0 : float
        Start of the adaptation (s).
    prior : complex
        The initial estimate (px/m).
    filter_rate : float
        The swapping filters' pole (1/s).
    forgetting : float
        In (0, 1]: the weight kept of data one second old.
    p0 : float
        Initial gain (1/(m^2 s)).
    z_ref : complex or pair, optional
        As for :class:`GradientEstimator`.

    Examples
    --------
    >>> est = RLSEstimator(0.002, prior=-400 - 100j)
    >>> est.update(0.0, None, 0j), est.frames_skipped
    ((-400-100j), 1)
    """

    @remember
    def __init__(
        self,
        dt: float,
        t0: float = _ID["t0"],
        prior: complex = _PRIOR,
        filter_rate: float = _ID["filter_rate"],
        forgetting: float = _ID["forgetting"],
        p0: float = _ID["p0"],
        z_ref=None,
    ):
        super().__init__(
            "rls",
            period(dt),
            prior=prior,
            z_ref=z_ref,
            t0=t0,
            filter_rate=filter_rate,
            forgetting=forgetting,
            p0=p0,
        )


def _gains(name: str, value) -> tuple[float, float]:
    if is_number(value):
        return (float(value), float(value))
    try:
        a, b = pair(value)
    except (TypeError, ValueError):
        raise TypeError(
            f"{name}: expected a gain or a pair of gains, got {_brief(value)}"
        ) from None
    return (real(name, a), real(name, b))


class PILaw(RegisteredLaw):
    """The certainty-equivalence PI law of eq. (12), one frame of ``dt`` at a time.

    :func:`visctrl.pi_controller` with its inputs held over each
    frame (the discrete law of a sampled loop):
    ``u_k = (dxsd_k - K1 e_k - K0 I_k) / xi_k`` with ``e_k = xs_k - xsd_k``
    and ``I_{k+1} = I_k + dt e_k``.  On a frame that did not arrive the
    integral stands still and the last command is held (zero before the
    first frame).

    Parameters
    ----------
    k1, k0 : float or pair of float
        Proportional and integral gains (1/s, 1/s^2), per axis or for both.
    dt : float
        Frame period (s).
    latency_frames : int, default 0
        Frames each frame arrives late (exposed at ``t - latency_frames * dt``):
        with L > 0 the law predicts the point now as
        ``xs + xi (w_now - w_exposed)`` from the end point's mean velocities
        over the last L frames (:func:`visctrl.compensated`), which
        :meth:`update` then takes as ``vel`` or ``position=``.
    bumpless : bool, default False
        Start bumpless (``[controller] bumpless``): ``xs - xsd`` and ``dxsd``
        of the first frame that arrives are the law's start offsets, so that
        its first command is zero and the error still obeys eq. (12)'s
        dynamics.

    Examples
    --------
    >>> law = PILaw(10.0, 25.0, 0.001)
    >>> law.update(0.0, 101 + 50j, 100 + 50j, 0j, -400 + 0j)  # (0 - 10 * 1) / -400
    (0.025+0j)
    >>> law.update(0.001, None, 100 + 50j, 0j, -400 + 0j), law.frames_skipped
    ((0.025+0j), 1)

    One frame late, the point a frame ago plus ``xi`` times the 1 mm moved since:

    >>> late = PILaw(10.0, 0.0, 0.001, latency_frames=1)
    >>> late.update(0.0, 100.4 + 50j, 100 + 50j, 0j, -400 + 0j, 1.0 + 0j)  # 100.4 - 0.4
    0j

    Bumpless, the first command is zero, the next the error's change times ``-K1``:

    >>> soft = PILaw(10.0, 25.0, 0.001, bumpless=True)
    >>> soft.update(0.0, 101 + 50j, 100 + 50j, 0j, -400 + 0j)
    0j
    >>> u = soft.update(0.001, 100.5 + 50j, 100 + 50j, 0j, -400 + 0j)
    >>> round(u.real, 12), u.imag  # (-10 (0.5 - 1) - 25 * 0.001) / -400
    (-0.0124375, 0.0)
    """

    @remember
    def __init__(self, k1, k0, dt: float, *, latency_frames: int = 0, bumpless: bool = False):
        k1, k0 = _gains("k1", k1), _gains("k0", k0)
        period(dt)  # named before the gains' scenario checks
        keys = dict(k1=k1, k0=k0, bumpless=bumpless)
        super().__init__("algebraic-pi", dt, latency_frames=latency_frames, **keys)

    def update(self, t: float, xs, xsd, dxsd, xi, vel=None, *, position=None) -> complex:
        """Take the frame measured at ``t`` and return the command ``u`` to hold until the next.

        Parameters
        ----------
        t : float
            Time of the frame (s), later than the previous call's.
        xs : complex, pair of float or None
            The measured image point (px); ``None`` or NaN where the frame did
            not arrive (the last command is held).
        xsd, dxsd : complex or pair of float
            The desired image point (px) and its velocity (px/s).
        xi : complex or pair of float
            The estimate of ``xi`` (px/m).
        vel : complex or pair of float, optional
            With ``latency_frames`` > 0: the end point's mean velocity over
            the last frame, now (m/s).  Give ``vel`` or ``position``.
        position : complex or pair of float, optional
            With ``latency_frames`` > 0: the end point's position now (m); the
            velocity is its displacement since the previous call over the
            time between them (zero at the first call).

        Returns
        -------
        complex
            The task-space velocity command (m/s).

        Raises
        ------
        TypeError, ValueError
            Naming the argument that is not a number, a point or finite, a
            zero ``xi``, or a time that does not increase.
        """
        # A complex xi (the usual one) is compared inline: this is the hot path.
        if xi == 0 if xi.__class__ is complex else _is_zero("xi", xi):
            raise zero_xi(xi)
        if "vel" not in self.inputs:
            if vel is not None or position is not None:
                name = "vel" if vel is not None else "position"
                raise TypeError(f"{name}: a law without latency_frames predicts nothing")
            return self._command(self._frame(t, xs, (xsd, dxsd, xi), self.inputs))
        if position is not None:
            if vel is not None:
                raise TypeError("vel: give the velocity or position=, not both")
            return super().update(t, xs, xsd, dxsd, xi, position=position)
        if vel is None:
            raise TypeError(
                "vel: expected the end point's velocity now (a complex number or a pair) "
                "or position=, got None"
            )
        return self._command(self._frame(t, xs, (xsd, dxsd, xi, vel), self.inputs))
