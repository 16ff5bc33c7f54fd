"""A CasADi NMPC for quadpulley: the paper's model (eqs. 1-6) in CasADi, direct multiple
shooting, and a real-time iteration (RTI) per control step: one Gauss-Newton SQP step from
the previous solution shifted by one step (the warm start), its QP solved by HPIPM (a Riccati
interior point for optimal control, shipped with CasADi; `--qp qrqp` or `--qp osqp` instead).
It tracks a reference that glides from the start to the goal, like lqr.py, and knows nothing
of the plates: the audit says what that costs.

    quadpulley run worlds/paper-fig2.toml --controller 'python3 examples/python/casadi_nmpc.py'

Needs `pip install casadi numpy`. The vehicle parameters, dt, the input bounds (`mpc.bounds`)
and the start and goal are read from the tool's hello; nothing of the world is hard-coded. The
model is adapted from the developers' independent CasADi model of the paper (repeated here so
that the example stands alone) and agrees with `quadpulley model` to 2e-15 in xdot; the hover
input is the true one (the body holds the pulley's reaction torque, eq. 5).

Horizon and weights (stated here, none taken from the world's [mpc], which tunes the built-in
planner): N = 25 nodes of dt (1 s at 40 ms), cost 0.5 sum Q (x - x_ref)^2 + R (u - u_hover)^2
with Q = 20 on load position and cable length, 20 on roll-pitch-yaw, 2 on load velocity and
cable length rate, 1 on cable direction, cable and body rates; R = 0.2 on thrust, 200 on the
moments, 500 on the winch torque; the terminal node 10 Q. The reference moves the load along
a smoothstep from start to goal at a peak speed of 2 m/s, then holds the goal. IPOPT solving
the same problem to convergence each step took a median 121 ms (5 iterations): three periods,
hence the RTI.
"""

import argparse
import os
import sys
import time

import casadi as ca
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from quadpulley_controller import Controller, serve  # noqa: E402

NX, NU = 20, 5
N = 25                  # horizon nodes (N dt = 1 s at dt = 40 ms); --horizon sets it
V_PEAK = 2.0            # m/s: the reference's peak speed (a smoothstep: 1.5 times its mean)

# diagonal weights of the least-squares cost
Q = np.ones(NX)
Q[0:3], Q[18] = 20.0, 20.0     # load position, cable length
Q[3:6] = 1.0                   # cable direction
Q[6:9] = 20.0                  # roll, pitch, yaw
Q[9:12], Q[19] = 2.0, 2.0      # load velocity, cable length rate
Q[12:18] = 1.0                 # cable and body rates
R = np.array([0.2, 200.0, 200.0, 200.0, 500.0])
TERMINAL = 10.0


def state(spec):
    """The model's 20 states of a world's `initial` or `goal` table."""
    return np.array(spec["load_position"] + spec["cable_direction"] + spec["attitude"]
                    + spec["load_velocity"] + spec["cable_angular_velocity"]
                    + spec["body_rates"] + [spec["cable_length"], spec["cable_length_rate"]],
                    dtype=float)


# ------------------------------------------------------------------------------ the model
def rotation(phi):
    """R = Rz(yaw) Ry(pitch) Rx(roll): body to inertial (z up)."""
    cr, sr = ca.cos(phi[0]), ca.sin(phi[0])
    cp, sp = ca.cos(phi[1]), ca.sin(phi[1])
    cy, sy = ca.cos(phi[2]), ca.sin(phi[2])
    Rx = ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, cr, -sr), ca.horzcat(0, sr, cr))
    Ry = ca.vertcat(ca.horzcat(cp, 0, sp), ca.horzcat(0, 1, 0), ca.horzcat(-sp, 0, cp))
    Rz = ca.vertcat(ca.horzcat(cy, -sy, 0), ca.horzcat(sy, cy, 0), ca.horzcat(0, 0, 1))
    return Rz @ Ry @ Rx


def dynamics(v, x, u):
    """xdot of eqs. 1-6 for the hello's `vehicle` table `v` (state and input order of the
    protocol: xL, p, roll-pitch-yaw, vL, omega, Omega, L, Ldot; f, M, tau)."""
    mQ, mL, g = v["mass_quadrotor"], v["mass_load"], v["gravity"]
    IQ = ca.DM(np.diag(v["inertia"]))
    Ip, r = v["pulley_inertia"], v["pulley_radius"]
    p, phi, vL, om, Om = x[3:6], x[6:9], x[9:12], x[12:15], x[15:18]
    L, Ld = x[18], x[19]
    f, M, tau = u[0], u[1:4], u[4]
    e3 = ca.DM([0, 0, 1])
    F = f * (rotation(phi) @ e3)                                         # thrust (inertial)
    pdot = ca.cross(om, p)                                               # eq. 2
    omdot = (-ca.cross(p, F) - 2 * mQ * Ld * om) / (mQ * L)              # eq. 4
    Omdot = ca.solve(IQ, M - tau * ca.DM([1, 0, 0]) - ca.cross(Om, IQ @ Om))  # eq. 5
    # eq. 6 by block elimination of its 4x4 system
    mt = mQ + mL
    b = ca.dot(p, F) * p - mQ * L * ca.dot(pdot, pdot) * p
    Ldd = (tau - mL * r * ca.dot(p, b) / mt) / (Ip / r + mL * r * mQ * ca.dot(p, p) / mt)
    vLdot = (b + mQ * p * Ldd) / mt - g * e3
    cr, sr = ca.cos(phi[0]), ca.sin(phi[0])
    cp, tp = ca.cos(phi[1]), ca.tan(phi[1])
    phidot = ca.vertcat(Om[0] + sr * tp * Om[1] + cr * tp * Om[2],    # W(Phi)^-1 Omega
                        cr * Om[1] - sr * Om[2],
                        (sr * Om[1] + cr * Om[2]) / cp)
    return ca.vertcat(vL, pdot, phidot, vLdot, omdot, Omdot, Ld, Ldd)


def model(vehicle, dt):
    """The continuous dynamics f(x, u) and one RK4 step F(x, u) of dt, as CasADi Functions."""
    x, u = ca.SX.sym("x", NX), ca.SX.sym("u", NU)
    f = ca.Function("f", [x, u], [dynamics(vehicle, x, u)])
    k1 = f(x, u)
    k2 = f(x + dt / 2 * k1, u)
    k3 = f(x + dt / 2 * k2, u)
    k4 = f(x + dt * k3, u)
    F = ca.Function("F", [x, u], [x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
    return f, F


def hover_input(vehicle):
    """The true hover equilibrium [(mQ + mL) g, tau_h, 0, 0, tau_h], tau_h = -mL r g."""
    tau_h = -vehicle["mass_load"] * vehicle["pulley_radius"] * vehicle["gravity"]
    return np.array([(vehicle["mass_quadrotor"] + vehicle["mass_load"]) * vehicle["gravity"],
                     tau_h, 0.0, 0.0, tau_h])


# ------------------------------------------------------------------------------ the NMPC
class Rti:
    """Multiple shooting over N nodes: w = [x_0, u_0, x_1, u_1, ..., x_N]. The cost is linear
    least squares, so its Gauss-Newton Hessian is constant; each step linearizes the shooting
    gaps x_{k+1} - F(x_k, u_k) at the current guess and solves one QP for the full step."""

    def __init__(self, F, u_hover, lo, hi, qpsol="hpipm"):
        self.u_hover, self.lo, self.hi = u_hover, lo, hi
        self.big = 1e6 if qpsol == "hpipm" else np.inf   # an absent bound: hpipm needs it finite
        nw = (N + 1) * NX + N * NU
        w = ca.SX.sym("w", nw)
        xs = [w[k * (NX + NU):k * (NX + NU) + NX] for k in range(N + 1)]
        us = [w[k * (NX + NU) + NX:(k + 1) * (NX + NU)] for k in range(N)]
        self.ix = np.array([np.arange(k * (NX + NU), k * (NX + NU) + NX) for k in range(N + 1)])
        self.iu = np.array([np.arange(k * (NX + NU) + NX, (k + 1) * (NX + NU)) for k in range(N)])
        # in hpipm's order and sign: A_k x_k + B_k u_k - x_{k+1}
        gaps = ca.vertcat(*[F(xs[k], us[k]) - xs[k + 1] for k in range(N)])
        self.gaps = ca.Function("gaps", [w], [gaps, ca.jacobian(gaps, w)])
        # the cost 0.5 (w - w_ref)' diag(s2) (w - w_ref): its Hessian is constant
        self.s2 = np.zeros(nw)
        for k in range(N + 1):
            self.s2[self.ix[k]] = Q * (TERMINAL if k == N else 1.0)
        for k in range(N):
            self.s2[self.iu[k]] = R
        self.H = ca.DM(ca.Sparsity.diag(nw), self.s2)
        opts = {"error_on_fail": False}
        if qpsol == "qrqp":
            opts.update(print_iter=False, print_header=False, print_info=False)
        if qpsol == "osqp":
            opts.update(osqp={"verbose": False, "eps_abs": 1e-6, "eps_rel": 1e-6})
        if qpsol == "hpipm":
            opts.update(N=N, nx=[NX] * (N + 1), nu=[NU] * N + [0], ng=[0] * (N + 1),
                        hpipm={"iter_max": 50, "warm_start": 0, "mode": "speed"})
        self.qp = ca.conic("qp", qpsol, {"h": self.H.sparsity(),
                                          "a": ca.jacobian(gaps, w).sparsity()}, opts)
        self.w = None

    def guess(self, x0):
        w = np.zeros(self.ix.size + self.iu.size)
        w[self.ix] = x0
        w[self.iu] = self.u_hover
        return w

    def shift(self, F):
        """The previous solution one step on, the last input repeated (the warm start)."""
        w = self.w.copy()
        w[self.ix[:-1].ravel()] = self.w[self.ix[1:].ravel()]
        w[self.iu[:-1].ravel()] = self.w[self.iu[1:].ravel()]
        w[self.ix[-1]] = np.array(F(w[self.ix[-2]], w[self.iu[-1]])).ravel()
        return w

    def step(self, x, xref, F):
        w = self.guess(x) if self.w is None else self.shift(F)
        wref = np.zeros_like(w)
        wref[self.ix] = xref
        wref[self.iu] = self.u_hover
        t0 = time.perf_counter()
        g, A = self.gaps(w)
        t1 = time.perf_counter()
        lbx = np.full(w.size, -self.big)
        ubx = np.full(w.size, self.big)
        lbx[self.ix[0]] = ubx[self.ix[0]] = x - w[self.ix[0]]     # the measured state
        lbx[self.iu] = np.maximum(self.lo - w[self.iu], -self.big)
        ubx[self.iu] = np.minimum(self.hi - w[self.iu], self.big)
        g = -np.array(g).ravel()
        sol = self.qp(h=self.H, g=self.s2 * (w - wref), a=A, lba=g, uba=g, lbx=lbx, ubx=ubx)
        st = self.qp.stats()
        ms = ((t1 - t0) * 1e3, (time.perf_counter() - t1) * 1e3)
        dw = np.array(sol["x"]).ravel()
        ok = bool(st.get("success", False)) and bool(np.all(np.isfinite(dw)))
        if ok:
            self.w = w + dw
        else:
            # a failed QP: fly the warm start (the previous plan), as a vehicle would
            w[self.ix[0]] = x
            self.w = w
        return ok, st, ms


class Nmpc(Controller):
    name = "casadi-nmpc-rti"
    version = "1"

    def __init__(self, qpsol="hpipm"):
        self.qpsol = qpsol

    def start(self, hello):
        w = hello["world"]
        self.dt = hello["dt"]
        self.x0, self.xg = state(w["initial"]), state(w["goal"])
        self.t_go = max(1.5 * np.linalg.norm(self.xg[0:3] - self.x0[0:3]) / V_PEAK, self.dt)
        _, self.F = model(w["vehicle"], self.dt)
        b = w["mpc"].get("bounds", {})
        names = ["thrust", "moment_x", "moment_y", "moment_z", "pulley_torque"]
        lo = np.array([(b.get(n) or [-np.inf, np.inf])[0] for n in names])
        hi = np.array([(b.get(n) or [-np.inf, np.inf])[1] for n in names])
        t0 = time.perf_counter()
        self.rti = Rti(self.F, hover_input(w["vehicle"]), lo, hi, self.qpsol)
        self.ms, self.failures = [], 0
        print(f"casadi-nmpc: N = {N}, QP {self.qpsol}, dt = {self.dt}, built in "
              f"{(time.perf_counter() - t0) * 1e3:.0f} ms, input bounds {lo} .. {hi}")

    def reference(self, t):
        """The state reference at time t: a smoothstep of the load from start to goal."""
        s = min(max(t / self.t_go, 0.0), 1.0)
        blend, rate = s * s * (3 - 2 * s), 6 * s * (1 - s) / self.t_go
        x = self.xg.copy()
        x[0:3] = self.x0[0:3] + blend * (self.xg[0:3] - self.x0[0:3])
        x[9:12] = rate * (self.xg[0:3] - self.x0[0:3])
        return x

    def step(self, t, x, u_applied):
        t0 = time.perf_counter()
        x = np.asarray(x, dtype=float)
        xref = np.array([self.reference(t + k * self.dt) for k in range(N + 1)])
        ok, st, (lin_ms, qp_ms) = self.rti.step(x, xref, self.F)
        self.failures += not ok
        wsol = self.rti.w
        u = np.clip(wsol[self.rti.iu[0]], self.rti.lo, self.rti.hi)
        ms = (time.perf_counter() - t0) * 1e3
        self.ms.append(ms)
        solver = {"status": "ok" if ok else "qp_failed",
                  "qp_status": "solved" if ok else "numerical_error",
                  "sqp_iterations": 1,
                  "qp_iterations": max(int(st.get("iter_count", 0)), 0),  # osqp says -1
                  "qp_failures": int(not ok), "linearize_ms": lin_ms, "qp_ms": qp_ms}
        return {"u": u, "plan": [wsol[i] for i in self.rti.ix[1:]], "solve_ms": ms,
                "solver": solver}

    def finish(self, bye):
        if self.ms:
            ms = np.array(self.ms)
            print(f"casadi-nmpc: {len(ms)} steps, solve ms median {np.median(ms):.1f} "
                  f"max {ms.max():.1f}, QP failures {self.failures}, verdict {bye.get('verdict')}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--horizon", type=int, default=N, help=f"nodes of dt (default {N})")
    ap.add_argument("--qp", default="hpipm", choices=["hpipm", "qrqp", "osqp"],
                    help="CasADi's QP solver (default hpipm, a Riccati interior point)")
    args = ap.parse_args()
    N = args.horizon
    serve(Nmpc(args.qp))
