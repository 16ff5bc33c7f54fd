"""Hover-and-go LQR for quadpulley, in NumPy: the model linearized at the goal (finite
differences of one RK4 step of dt, from `quadpulley model`), a discrete LQR gain, and a
reference that glides from the start to the goal. It knows nothing of the plates: the audit
says what that costs.

    quadpulley run worlds/paper-fig2.toml --controller 'python3 examples/python/lqr.py'
"""

import json
import os
import subprocess
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from quadpulley_controller import Controller, serve  # noqa: E402

NX, NU = 20, 5


def state(spec):
    """The model's 20 states of a world's `initial` or `goal` table."""
    return np.array(spec["load_position"] + spec["cable_direction"] + spec["attitude"]
                    + spec["load_velocity"] + spec["cable_angular_velocity"]
                    + spec["body_rates"] + [spec["cable_length"], spec["cable_length_rate"]],
                    dtype=float)


class Model:
    """`quadpulley model`: x_next (one RK4 step of dt) and xdot for batches of (x, u)."""

    def __init__(self, hello):
        cmd = [hello.get("tool_path") or "quadpulley", "model"]
        if hello.get("world_file"):
            cmd += ["--world", hello["world_file"]]
        self.cmd = cmd

    def __call__(self, pairs):
        text = "".join(json.dumps({"x": list(map(float, x)), "u": list(map(float, u))}) + "\n"
                       for x, u in pairs)
        out = subprocess.run(self.cmd, input=text, capture_output=True, text=True, check=True)
        rows = [json.loads(line) for line in out.stdout.splitlines() if line.strip()]
        return ([np.array(r["x_next"]) for r in rows], [np.array(r["xdot"]) for r in rows])


def linearize(model, x, u, eps=1e-6):
    pairs = [(x, u)]
    pairs += [(x + eps * np.eye(NX)[i], u) for i in range(NX)]
    pairs += [(x, u + eps * np.eye(NU)[j]) for j in range(NU)]
    nxt, _ = model(pairs)
    A = np.column_stack([(nxt[1 + i] - nxt[0]) / eps for i in range(NX)])
    B = np.column_stack([(nxt[1 + NX + j] - nxt[0]) / eps for j in range(NU)])
    return A, B


def hover_input(model, x, u):
    """The input that holds `x` still (Newton on xdot = 0, least squares)."""
    for _ in range(5):
        eps = 1e-6
        pairs = [(x, u)] + [(x, u + eps * np.eye(NU)[j]) for j in range(NU)]
        _, xd = model(pairs)
        J = np.column_stack([(xd[1 + j] - xd[0]) / eps for j in range(NU)])
        u = u - np.linalg.lstsq(J, xd[0], rcond=None)[0]
    return u


def riccati(A, B, Q, R, iterations=600):
    """The LQR gain K and cost-to-go P: a finite-horizon Riccati recursion run long, which
    needs no stabilizability of the redundant cable-direction coordinate (|p| = 1), where a
    DARE solver would."""
    P = Q.copy()
    for _ in range(iterations):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ (A - B @ K)
        P = 0.5 * (P + P.T)
    return K, P


class Lqr(Controller):
    name = "lqr-hover-and-go"
    version = "1"

    def start(self, hello):
        w = hello["world"]
        self.dt = hello["dt"]
        self.t_go = 0.6 * hello["t_final"]
        self.x0, self.xg = state(w["initial"]), state(w["goal"])
        model = Model(hello)
        v = w["vehicle"]
        g = v["gravity"]
        u0 = np.array([(v["mass_quadrotor"] + v["mass_load"]) * g, 0, 0, 0,
                       -v["mass_load"] * g * v["pulley_radius"]])
        self.u_hover = hover_input(model, self.xg, u0)
        self.A, self.B = A, B = linearize(model, self.xg, self.u_hover)
        q = np.ones(NX)
        q[0:3], q[18] = 20.0, 20.0        # load position, cable length
        q[9:12], q[19] = 2.0, 2.0         # their rates
        q[12:18] = 0.1                    # cable and body rates
        r = np.array([0.2, 20.0, 20.0, 20.0, 50.0])
        self.q, self.r = q, r
        self.K, self.P = riccati(A, B, np.diag(q), np.diag(r))
        b = w["mpc"].get("bounds", {})
        names = ["thrust", "moment_x", "moment_y", "moment_z", "pulley_torque"]
        self.lo = np.array([(b.get(n) or [-np.inf, np.inf])[0] for n in names])
        self.hi = np.array([(b.get(n) or [-np.inf, np.inf])[1] for n in names])
        print(f"lqr: hover input {self.u_hover}, gain norm {np.linalg.norm(self.K):.1f}")

    def reference(self, t):
        s = min(max(t / self.t_go, 0.0), 1.0)
        blend, rate = s * s * (3 - 2 * s), 6 * s * (1 - s) / self.t_go
        x = self.xg.copy()
        x[0:3] = self.x0[0:3] + blend * (self.xg[0:3] - self.x0[0:3])
        x[9:12] = rate * (self.xg[0:3] - self.x0[0:3])
        return x

    def step(self, t, x, u_applied):
        e = np.asarray(x) - self.reference(t)
        u = self.u_hover - self.K @ e
        return np.clip(u, self.lo, self.hi)


if __name__ == "__main__":
    serve(Lqr())
