"""A client of quadpulley's controller protocol, with no dependencies beyond Python 3.8.

quadpulley starts your program and speaks JSON lines on its stdin and stdout:

    tool:  {"type": "hello", "protocol": 1, "dt": .., "seed": .., "state_names": [20],
            "input_names": [5], "world": {...}, "plates": [...], "tool_path": .., ...}
    you:   {"type": "hello", "name": .., "version": ..}
    tool:  {"type": "step", "k": 0, "t": 0.0, "x": [20], "u_applied": [5]}     (every dt)
    you:   {"u": [5], "plan": [[20], ...]?, "solve_ms": ..?, "solver": {..}?}
    tool:  {"type": "bye", "outcome": {..}, "verdict": "pass" | "fail" | "xfail" | null}

Subclass `Controller`, override `step` (and `start`, `finish` if you need them), and call
`serve(MyController())`. Your reply is timed by quadpulley: later than dt, it is a deadline
miss and the previous input is held. While serving, `print` goes to stderr (quadpulley keeps
it in controller.log): stdout is the protocol's.
"""

import json
import sys
import time

PROTOCOL = 1

# the model's state order (SI units; angles roll, pitch, yaw), as in the hello
STATE_NAMES = ["xL", "yL", "zL", "px", "py", "pz", "roll", "pitch", "yaw", "vxL", "vyL",
               "vzL", "wx", "wy", "wz", "Wx", "Wy", "Wz", "L", "Ldot"]
INPUT_NAMES = ["f", "Mx", "My", "Mz", "tau"]


class Controller:
    """Override `step`; `name` and `version` are sent in the hello."""

    name = "python-controller"
    version = "0"

    def start(self, hello):
        """The tool's hello: `hello["world"]` is the resolved world, `hello["dt"]` the period."""

    def step(self, t, x, u_applied):
        """The 5 inputs [f, Mx, My, Mz, tau] for the measured state `x` at time `t`, or a dict
        with "u" and optionally "plan" (states at t + dt, t + 2 dt, ...) and "solver"."""
        raise NotImplementedError

    def finish(self, bye):
        """The run is over: `bye["verdict"]`, `bye["outcome"]`."""


def _floats(v):
    # plain floats (NumPy scalars are not JSON); repr is the shortest round-trip form
    return [float(a) for a in v]


def serve(controller, stdin=None, stdout=None):
    """Runs the protocol until the tool says bye or closes stdin."""
    stdin = stdin or sys.stdin
    out = stdout or sys.stdout
    sys.stdout = sys.stderr  # a stray print must not break the protocol

    def send(obj):
        out.write(json.dumps(obj, allow_nan=False) + "\n")
        out.flush()

    hello = json.loads(stdin.readline())
    if hello.get("protocol") != PROTOCOL:
        raise SystemExit(f"quadpulley speaks protocol {hello.get('protocol')}, this client {PROTOCOL}")
    controller.start(hello)
    send({"type": "hello", "protocol": PROTOCOL, "name": controller.name,
          "version": controller.version})
    for line in stdin:
        if not line.strip():
            continue
        msg = json.loads(line)
        if msg.get("type") == "bye":
            controller.finish(msg)
            return
        t0 = time.perf_counter()
        r = controller.step(msg["t"], msg["x"], msg["u_applied"])
        ms = (time.perf_counter() - t0) * 1e3
        reply = dict(r) if isinstance(r, dict) else {"u": r}
        reply["u"] = _floats(reply["u"])
        if "plan" in reply:
            reply["plan"] = [_floats(s) for s in reply["plan"]]
        reply.setdefault("solve_ms", ms)
        send(reply)
