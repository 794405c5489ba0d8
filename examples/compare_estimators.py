"""Swap estimators in a hand-wired loop: every estimator has ports xs, vel -> xi.

python examples/compare_estimators.py [--fast] [--out FIGURE.png]
"""

import argparse

import control as ct
import numpy as np
from matplotlib.figure import Figure

import visctrl as vc

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--fast", action="store_true", help="short horizon")
parser.add_argument("--out", default="compare_estimators.png", help="figure file")
args = parser.parse_args()

cam, arm = vc.CameraSpec(theta_deg=120.0), vc.ArmSpec()
camera = vc.camera(cam, arm)
z_ref = camera.output(0, [], arm.q0)
T = np.linspace(0.0, 1.0 if args.fast else 4.0, 1001 if args.fast else 4001)

fig = Figure(figsize=(8, 4.5), layout="constrained")
ax = fig.subplots()
for form in ("paper", "least-squares", "gradient", "rls"):
    # The only line that changes between the loops:
    ident = vc.blocks.estimator(vc.IdentifierSpec(form=form), z_ref=z_ref)
    loop = ct.interconnect(
        [vc.reference(camera=cam), camera, vc.kinematic_arm(arm), ident, vc.pi_controller()],
        inplist=[],
        outlist=["xi[0]", "xi[1]", "xs[0]", "xsd[0]"],
        outputs=["xi[0]", "xi[1]", "xs[0]", "xsd[0]"],
    )
    try:
        t, sig, _ = vc.simulate_loop(loop, T, rtol=1e-9, atol=1e-9)
        note = ""
    except vc.SimulationError as err:
        # A slow estimate, 120 degrees off at first, can steer the arm into a
        # singular configuration before it has converged.
        t, sig, _ = err.partial
        note = f"  (stopped: {err})"
    if not sig:
        print(f"{form:>14}: {note.strip()}")
        continue
    rel = np.abs(sig["xi[0]"] + 1j * sig["xi[1]"] - cam.xi) / abs(cam.xi)
    print(f"{form:>14}: |xi_hat - xi|/|xi| = {rel[-1]:.1e} at t = {t[-1]:g} s{note}")
    label = f"{form} (stopped at {t[-1]:.2g} s)" if note else form
    ax.semilogy(t, np.maximum(rel, 1e-17), label=label)

ax.set(xlabel="t (s)", ylabel="$|\\hat\\xi - \\xi|/|\\xi|$", title="Estimators in the same loop")
ax.grid(True, which="both", alpha=0.3)
ax.legend()
fig.savefig(args.out, dpi=100)
print(f"figure: {args.out}")
