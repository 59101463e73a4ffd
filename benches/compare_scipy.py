#!/usr/bin/env python3
"""Same-run comparison of softarm's forward kinematics against scipy.optimize.fsolve.

Both solve the same equations for the same robot: the force and moment balance of
Eqs. (15)-(16) with the corrected Eq. (8) substituted and slack sPAMs carrying nothing,
unknowns w = theta (cos phi, sin phi) and l. softarm's figure comes from
`softarm bench fk --json`, run here first, which also lists the triples it solved and its tips;
scipy's fsolve is timed on exactly those triples, with the analytic Jacobian (the strongest
fsolve there is), every solve must converge (ier == 1, or the balance holds to 1e-9 N at float precision), and every tip is checked
against softarm's.

Usage: python3 benches/compare_scipy.py [--softarm PATH] [--samples N]
"""

import argparse
import json
import math
import subprocess
import sys
import time
import warnings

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


def jacobian(x, p, params):
    """d residual / d (wx, wy, l), analytic: what softarm's Newton uses too."""
    wx, wy, length = x
    d = params["spam_offset_m"]
    kappa = params["backbone_bending_stiffness_nm_per_rad"]
    big_k = params["backbone_axial_stiffness_n_per_m"]
    j = [[kappa, 0.0, 0.0], [0.0, kappa, 0.0], [0.0, 0.0, big_k]]
    for i in range(3):
        psi = params["spam_angles_rad"][i]
        ux, uy = math.cos(psi), math.sin(psi)
        li = length - d * (wx * ux + wy * uy)
        if li <= params["spam_rest_length_m"][i]:
            continue
        k = p[i] * params["spam_stiffness_n_per_m_pa"][i]
        dt = [-k * d * ux, -k * d * uy, k]
        for c in range(3):
            j[0][c] -= d * ux * dt[c]
            j[1][c] -= d * uy * dt[c]
            j[2][c] += dt[c]
    return j


def tip(x):
    wx, wy, length = x
    theta = math.hypot(wx, wy)
    if theta < 1e-9:
        return [0.5 * length * wx, 0.5 * length * wy, length]
    lateral = length * (1 - math.cos(theta)) / theta**2
    return [lateral * wx, lateral * wy, length * math.sin(theta) / theta]


def main():
    warnings.simplefilter("ignore", RuntimeWarning)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--softarm", default="target/release/softarm")
    ap.add_argument("--samples", type=int, default=2000)
    args = ap.parse_args()

    out = subprocess.run([args.softarm, "bench", "fk", "--json", "--samples", str(args.samples)], check=True, capture_output=True, text=True)
    rust = json.loads(out.stdout)
    params = rust["params"]
    max_p = rust["max_pressure_pa"]

    triples = rust["pressures_pa"]
    x0 = [0.0, 0.0, params["backbone_rest_length_m"]]
    times = []
    for _ in range(3):
        start = time.perf_counter()
        for p in triples:
            fsolve(residual, x0, args=(p, params), fprime=jacobian, xtol=1e-12)
        times.append((time.perf_counter() - start) / len(triples) * 1e6)
    scipy_us = sorted(times)[len(times) // 2]

    # Both solve the same problem: every solve converged, and the tips agree.
    worst, failed = 0.0, 0
    for p, ours in zip(triples, rust["tips_m"]):
        x, _, ier, _ = fsolve(residual, x0, args=(p, params), fprime=jacobian, xtol=1e-12, full_output=True)
        # ier 4 or 5 ("not making good progress") also comes at the limit of float precision:
        # a solve counts when fsolve says so or when the balance holds to 1e-9 N.
        if ier != 1 and max(abs(r) for r in residual(x, p, params)) > 1e-9:
            failed += 1
            continue
        worst = max(worst, float(np.max(np.abs(np.array(tip(x)) - np.array(ours)))))

    ratio = scipy_us / rust["median_us_per_solve"]
    print(json.dumps({
        "samples": args.samples,
        "softarm_median_us_per_solve": rust["median_us_per_solve"],
        "scipy_fsolve_us_per_solve": scipy_us,
        "speedup": ratio,
        "max_tip_disagreement_m": worst,
        "fsolve_failures": failed,
    }, indent=2))
    print(f"softarm fk {rust['median_us_per_solve']:.3f} us, scipy fsolve {scipy_us:.1f} us: {ratio:.0f}x faster; answers agree to {worst:.1e} m")
    if failed:
        print(f"fsolve did not converge on {failed} of {len(triples)} triples", file=sys.stderr)
    return 0 if worst < 1e-6 and failed == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
