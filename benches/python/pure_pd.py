"""The paper's PD law (Eqs. 14-16) written in plain Python, operation for
operation as core/src/control/pd.rs computes it for a measured rate: the
pure-Python side of docs/python.md's speed table, and an independent check
of `balloon.Controller` (python/tests/test_controller.py: the same voltages
bit for bit)."""

import math


class PurePd:
    """``Φ_in = clamp(Φ_E + Kp·e + Kd·e')`` about ``lambda_eq``, the rate measured."""

    def __init__(self, kp, kd, lambda_eq, amplitude, omega, v_dc, v_ac, v_max=None):
        self.kp, self.kd = kp, kd
        self.lambda_eq, self.amplitude, self.omega = lambda_eq, amplitude, omega
        self.v_dc, self.v_ac, self.v_max = v_dc, v_ac, v_max

    @classmethod
    def of(cls, scene, lambda_eq):
        """The law of a `balloon.Scene` (control.kind = "pd", derivative = "measured")."""
        return cls(
            scene["control.kp"], scene["control.kd"], lambda_eq, scene["control.amplitude"],
            scene["load.omega"], scene["load.v_dc"], scene["load.v_ac"], scene.get("control").get("v_max"),
        )

    def step(self, t, lambda1, lambda1_dot):
        """The clamped voltage for the stretch and its rate read at ``t``."""
        wt = self.omega * t
        lambda_d = self.lambda_eq + self.amplitude * math.sin(wt)
        lambda_d_dot = self.amplitude * self.omega * math.cos(wt)
        error = lambda_d - lambda1
        phi_pd = self.kp * error + self.kd * (lambda_d_dot - lambda1_dot)
        v = (self.v_dc + self.v_ac * math.sin(wt)) + phi_pd
        if not math.isfinite(v):
            return 0.0
        v = max(v, 0.0)
        return v if self.v_max is None else min(v, self.v_max)
