"""Pitch-loop PID design with python-control (Anam et al. 2015, Sec. 4).

python-control has no PID tuner, so this is one in the spirit of MATLAB's:
pick a crossover frequency w_c and a phase margin (60 deg), and solve for

    C(s) = Kp (1 + 1/(Ti s) + Td s / (1 + Td s / N)),   Ti = 4 Td, N = 100,

such that |L(j w_c)| = 1 and arg L(j w_c) = -180 deg + PM, with L = C P.
Ti = 4 Td is the classic Ziegler-Nichols ratio, which leaves one phase equation
in Td and a gain equation in Kp. A negative-gain plant (ours: a downward push
at the bow pitches the nose down) simply yields negative gains, as the paper's.

The default crossover, 26 rad/s, is the bandwidth that the paper's tuner
read-out implies (response time 0.0767 s ~ 2 / w_c), and it is where the
paper's own gains cross over on this model.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass

import control
import numpy as np
from scipy.optimize import brentq

DERIVATIVE_FILTER_N = 100.0
TI_OVER_TD = 4.0

# Anam et al. 2015: MATLAB PID tuner result for the pitch loop.
PAPER_GAINS = {"kp": -60.1528757451922, "ki": -12.3345980314996, "kd": -26.6314325750794}


@dataclass(frozen=True)
class PidDesign:
    kp: float
    ki: float
    kd: float
    crossover_rad_s: float
    phase_margin_deg: float | None
    gain_margin_db: float | None
    rise_time_s: float
    settling_time_s: float
    overshoot_percent: float
    peak: float
    closed_loop_stable: bool
    closed_loop_poles: np.ndarray


def pid_transfer_function(kp: float, ki: float, kd: float, n: float = DERIVATIVE_FILTER_N) -> control.TransferFunction:
    """Kp + Ki/s + Kd s/(1 + (Kd/Kp) s/N): parallel PID with a filtered derivative."""
    s = control.tf("s")
    td = abs(kd / kp) if kp != 0 else 1e-3
    return kp + ki / s + kd * s / (1 + td * s / n)


def evaluate_pid(plant: control.TransferFunction, kp: float, ki: float, kd: float) -> PidDesign:
    """Margins and closed-loop step read-out of a PID on the given SISO plant."""
    controller = pid_transfer_function(kp, ki, kd)
    loop = controller * plant
    closed = control.feedback(loop, 1)
    poles = control.poles(closed)
    stable = bool(np.all(poles.real < 0))
    gm, pm, _, wcp = control.margin(loop)
    info = {}
    if stable:
        # Simulate long enough for the slowest closed-loop pole (often the integrator's) to settle.
        horizon = min(200.0, 10.0 / float(np.min(np.abs(poles.real))))
        info = control.step_info(closed, T=np.linspace(0.0, horizon, 20001))
    return PidDesign(
        kp=kp, ki=ki, kd=kd,
        crossover_rad_s=float(wcp) if np.isfinite(wcp) else float("nan"),
        phase_margin_deg=float(pm) if np.isfinite(pm) else None,
        gain_margin_db=float(20 * math.log10(gm)) if np.isfinite(gm) and gm > 0 else None,
        rise_time_s=float(info.get("RiseTime", float("nan"))),
        settling_time_s=float(info.get("SettlingTime", float("nan"))),
        overshoot_percent=float(info.get("Overshoot", float("nan"))),
        peak=float(info.get("Peak", float("nan"))),
        closed_loop_stable=stable,
        closed_loop_poles=poles,
    )


def tune_pid(plant: control.TransferFunction, crossover_rad_s: float = 26.0,
             phase_margin_deg: float = 60.0, ti_over_td: float = TI_OVER_TD) -> PidDesign:
    """Solve for the PID that meets the phase margin at the crossover (see module doc)."""
    w = crossover_rad_s
    P = complex(control.evalfr(plant, 1j * w))
    # Phase the controller must add so that arg L = -180 + PM, folded into (-180, 180].
    needed = math.radians(-180.0 + phase_margin_deg) - cmath.phase(P)
    needed = (needed + math.pi) % (2 * math.pi) - math.pi
    sign = 1.0
    if abs(needed) >= math.pi / 2:      # beyond a PID's +-90 deg: flip the gain's sign (180 deg)
        sign = -1.0
        needed = (needed + 2 * math.pi) % (2 * math.pi) - math.pi

    def shape(td: float) -> complex:
        s = 1j * w
        return 1 + 1 / (ti_over_td * td * s) + td * s / (1 + td * s / DERIVATIVE_FILTER_N)

    # The filtered derivative caps the phase lead, so scan for the first bracket, then refine.
    grid = np.logspace(-6, 3, 400) / w
    error = np.array([cmath.phase(shape(t)) - needed for t in grid])
    crossings = np.nonzero(np.sign(error[:-1]) != np.sign(error[1:]))[0]
    if crossings.size == 0:
        raise ValueError(f"no PID with Ti = {ti_over_td} Td reaches {phase_margin_deg} deg phase margin at "
                         f"{crossover_rad_s} rad/s (it needs {math.degrees(needed):.1f} deg of lead)")
    k = int(crossings[0])
    td = brentq(lambda t: cmath.phase(shape(t)) - needed, grid[k], grid[k + 1], xtol=1e-15)
    kp = sign / abs(P * shape(td))
    return evaluate_pid(plant, kp, kp / (ti_over_td * td), kp * td)


def siso_plant(A: np.ndarray, b: np.ndarray, c: np.ndarray) -> control.TransferFunction:
    """Minimal SISO transfer function c (sI - A)^-1 b (the unobservable rigid modes removed)."""
    system = control.ss(A, b.reshape(-1, 1), c.reshape(1, -1), np.zeros((1, 1)))
    return control.minreal(control.tf(system), tol=1e-6, verbose=False)


def format_design(title: str, d: PidDesign) -> str:
    def fmt(value, spec):
        return "n/a" if value is None or (isinstance(value, float) and not math.isfinite(value)) else format(value, spec)
    return "\n".join([
        title,
        f"  P = {d.kp:.6g}   I = {d.ki:.6g}   D = {d.kd:.6g}",
        f"  crossover {fmt(d.crossover_rad_s, '.3g')} rad/s, phase margin {fmt(d.phase_margin_deg, '.1f')} deg, "
        f"gain margin {fmt(d.gain_margin_db, '.1f')} dB",
        f"  rise time {fmt(d.rise_time_s, '.4f')} s, settling time {fmt(d.settling_time_s, '.3f')} s, "
        f"overshoot {fmt(d.overshoot_percent, '.1f')} %, peak {fmt(d.peak, '.3f')}",
        f"  closed loop {'stable' if d.closed_loop_stable else 'UNSTABLE'}",
    ])
