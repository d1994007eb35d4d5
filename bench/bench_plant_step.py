"""Cost of one RK4 step of the 12-state plant, beside the alternatives, in one run.

    python bench/bench_plant_step.py

Prints us per step and steps per second for: the compiled step the bench uses,
the Plant.step wrapper (thruster lag + step + nu_dot for the accelerometer),
and scipy's solve_ivp over one step as the accuracy reference's cost.
"""

from __future__ import annotations

import platform
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from plant.model import Plant, plant_arrays, rk4_step, state_derivative
from plant.vehicle import load_vehicle

VEHICLE = Path(__file__).resolve().parent.parent / "configs" / "vehicles" / "anam2015_bottom_heavy.yaml"


def per_call_us(fn, n: int) -> float:
    best = float("inf")
    for _ in range(5):                      # best of 5 on a shared, noisy machine
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e6


def main() -> None:
    vehicle = load_vehicle(VEHICLE)
    p = plant_arrays(vehicle)
    x = np.zeros(12)
    x[6:12] = [0.3, 0.05, 0.1, 0.02, 0.01, 0.03]
    thrust = np.array([2.0, 2.0, 1.0, 1.0])
    rk4_step(x, thrust, 0.004, p)           # compile (or load the cache) outside the timing
    plant = Plant(vehicle, x)
    inputs = [0.04, 0.04, 0.02, 0.02]

    rk4 = per_call_us(lambda: rk4_step(x, thrust, 0.004, p), 50_000)
    wrapped = per_call_us(lambda: plant.step(inputs, 0.004), 20_000)
    ivp = per_call_us(lambda: solve_ivp(lambda t, y: state_derivative(y, thrust, p), (0, 0.004), x,
                                        method="RK45", rtol=1e-9, atol=1e-12), 300)
    print(f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, python {platform.python_version()}")
    print(f"{'what':40s} {'us/step':>10s} {'steps/s':>12s}")
    for name, us in (("rk4_step (compiled, numba)", rk4), ("Plant.step (lag + rk4 + nu_dot)", wrapped),
                     ("solve_ivp RK45 over one step", ivp)):
        print(f"{name:40s} {us:10.2f} {1e6 / us:12.0f}")
    print(f"budget at 1 kHz: 1000 us; rk4_step uses {rk4 / 10:.2f} % of it")


if __name__ == "__main__":
    main()
