#!/usr/bin/env python3
"""Same-run comparison of softarm's forward kinematics against scipy.optimize.fsolve.

Both solve the same equations for the same robot: the force and moment balance of
Eqs. (15)-(16) with the corrected Eq. (8) substituted and slack sPAMs carrying nothing,
unknowns w = theta (cos phi, sin phi) and l. softarm's figure comes from
`softarm bench fk --json`, run here first; scipy's is timed on random triples from the same
distribution, and a few answers are checked against `softarm model fk`.

Usage: python3 benches/compare_scipy.py [--softarm PATH] [--samples N]
"""

import argparse
import json
import math
import random
import subprocess
import sys
import time

import numpy as np
from scipy.optimize import fsolve


def residual(x, p, params):
    wx, wy, length = x
    d = params["spam_offset_m"]
    kappa = params["backbone_bending_stiffness_nm_per_rad"]
    big_k = params["backbone_axial_stiffness_n_per_m"]
    r = [kappa * wx, kappa * wy, big_k * (length - params["backbone_rest_length_m"])]
    for i in range(3):
        psi = params["spam_angles_rad"][i]
        ux, uy = math.cos(psi), math.sin(psi)
        li = length - d * (wx * ux + wy * uy)
        t = p[i] * params["spam_stiffness_n_per_m_pa"][i] * max(0.0, li - params["spam_rest_length_m"][i])
        r[0] -= d * t * ux
        r[1] -= d * t * uy
        r[2] += t
    return r


def tip(x):
    wx, wy, length = x
    theta = math.hypot(wx, wy)
    if theta < 1e-9:
        return [0.5 * length * wx, 0.5 * length * wy, length]
    lateral = length * (1 - math.cos(theta)) / theta**2
    return [lateral * wx, lateral * wy, length * math.sin(theta) / theta]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--softarm", default="target/release/softarm")
    ap.add_argument("--samples", type=int, default=2000)
    args = ap.parse_args()

    out = subprocess.run([args.softarm, "bench", "fk", "--json", "--samples", str(args.samples)], check=True, capture_output=True, text=True)
    rust = json.loads(out.stdout)
    params = rust["params"]
    max_p = rust["max_pressure_pa"]

    rng = random.Random(1)
    triples = [[rng.uniform(0, max_p) for _ in range(3)] for _ in range(args.samples)]
    x0 = [0.0, 0.0, params["backbone_rest_length_m"]]
    times = []
    for _ in range(3):
        start = time.perf_counter()
        for p in triples:
            fsolve(residual, x0, args=(p, params), xtol=1e-12)
        times.append((time.perf_counter() - start) / len(triples) * 1e6)
    scipy_us = sorted(times)[len(times) // 2]

    # Spot-check that both solve the same problem.
    worst = 0.0
    for p in triples[:5]:
        x = fsolve(residual, x0, args=(p, params), xtol=1e-12)
        fk = subprocess.run([args.softarm, "model", "fk", "--json", "--pressures", ",".join(f"{v!r}" for v in p)], check=True, capture_output=True, text=True)
        ours = json.loads(fk.stdout)["tip_m"]
        worst = max(worst, float(np.max(np.abs(np.array(tip(x)) - np.array(ours)))))

    ratio = scipy_us / rust["median_us_per_solve"]
    print(json.dumps({
        "samples": args.samples,
        "softarm_median_us_per_solve": rust["median_us_per_solve"],
        "scipy_fsolve_us_per_solve": scipy_us,
        "speedup": ratio,
        "max_tip_disagreement_m": worst,
    }, indent=2))
    print(f"softarm fk {rust['median_us_per_solve']:.3f} us, scipy fsolve {scipy_us:.1f} us: {ratio:.0f}x faster; answers agree to {worst:.1e} m")
    return 0 if worst < 1e-6 else 1


if __name__ == "__main__":
    sys.exit(main())
