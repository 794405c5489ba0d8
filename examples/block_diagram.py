"""Build the paper's kinematic loop by hand from visctrl's blocks and simulate it.

Every block is a named python-control system; ``control.interconnect`` wires
them by signal name, ``control.input_output_response`` runs the loop.

    python examples/block_diagram.py [--fast] [--out FIGURE.png]
"""

import argparse

import control as ct
import numpy as np
from matplotlib.figure import Figure

import visctrl as vc

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--fast", action="store_true", help="short horizon, loose tolerances")
parser.add_argument("--out", default="block_diagram.png", help="figure file")
args = parser.parse_args()

# The problem: the paper's camera (theta = 30 deg) and arm, seen through eq. (4).
cam_spec = vc.CameraSpec(theta_deg=30.0)
arm_spec = vc.ArmSpec(q0=(2.0, -1.5))

camera = vc.camera(cam_spec, arm_spec)
systems = [
    vc.reference(vc.ReferenceSpec(shape="circle", center=(-0.3, 0.1), radius=0.1), cam_spec),
    camera,
    vc.kinematic_arm(arm_spec),
    # The identifier never sees the camera's parameters, only xs and vel.
    vc.algebraic_identifier(
        vc.IdentifierSpec(prior_alpha=-400.0, prior_theta_deg=0.0),
        z_ref=camera.output(0, [], arm_spec.q0),
    ),
    vc.pi_controller(vc.ControllerSpec(k1=(10.0, 10.0), k0=(25.0, 25.0))),
]
signals = ["xs[0]", "xs[1]", "xsd[0]", "xsd[1]", "xi[0]", "xi[1]", "u[0]", "u[1]"]
loop = ct.interconnect(systems, inplist=[], outlist=signals, outputs=signals, name="loop")

T = np.linspace(0.0, 1.0 if args.fast else 6.0, 1001 if args.fast else 6001)
tol = 1e-8 if args.fast else 1e-10
resp = ct.input_output_response(
    loop,
    T,
    0,
    vc.initial_state(loop),
    solve_ivp_method="DOP853",
    solve_ivp_kwargs={"rtol": tol, "atol": tol},
)
y = dict(zip(resp.output_labels, resp.outputs, strict=True))

xi_hat = y["xi[0]"][-1] + 1j * y["xi[1]"][-1]
alpha, theta = vc.alpha_theta(xi_hat)
err = np.hypot(y["xs[0]"] - y["xsd[0]"], y["xs[1]"] - y["xsd[1]"])
print(f"identified alpha = {alpha:.4f} px/m, theta = {np.degrees(theta):.6f} deg")
print(f"true       alpha = {cam_spec.alpha_value:.4f} px/m, theta = {cam_spec.theta_deg} deg")
print(f"tracking error: {err[0]:.1f} px at t = 0, {err[-1]:.2e} px at t = {T[-1]:g} s")

fig = Figure(figsize=(10, 4), layout="constrained")
ax = fig.subplots(1, 2)
ax[0].plot(y["xsd[0]"], y["xsd[1]"], "k--", label="desired")
ax[0].plot(y["xs[0]"], y["xs[1]"], label="end point")
ax[0].set(xlabel="$x_{s1}$ (px)", ylabel="$x_{s2}$ (px)", aspect="equal", title="screen")
ax[0].legend()
ax[1].semilogy(T, np.maximum(err, 1e-16))
ax[1].set(xlabel="t (s)", ylabel="$|x_s - x_{sd}|$ (px)", title="tracking error")
fig.savefig(args.out, dpi=100)
print(f"figure: {args.out}")
