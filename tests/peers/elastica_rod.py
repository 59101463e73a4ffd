"""The simulator's rod against PyElastica, a Cosserat-rod solver that shares no code with it (#31).

For each case, `softarm sim statics --json` gives softarm's rest shape and the rod it solved:
length, bending and axial stiffness, mass, the sPAMs' offsets and angles, and their tensions.
This script builds the same rod in PyElastica, clamped at the base, with gravity on its mass and
on the tip's and the payload's, and the sPAMs as tendons held on its surface at every node (the
o-rings): each pulls with its tension along its own path, so the last node takes the follower
force along the tendon's end tangent, with its moment about the centre line, and each node
between takes the tendon's wrap, T (t_out - t_in), with its moment. It damps the rod to rest and
compares: the tip within 2 mm and the shape's RMS within 2 mm of softarm's, and the tendons'
lengths on PyElastica's shape within 1 mm of softarm's (which set the tensions).

In the wrinkled regime, where PyElastica's linear material does not apply, it checks softarm's
sections against the analytic moment-curvature law of an inflated membrane tube (Comer and
Levy 1963), computed here with scipy from the wall's tension.

Usage: elastica_rod.py SOFTARM_BINARY [--config FILE]...; exit 1 on any miss. The config must
make the rod the truth (`--config config/robots/rod.toml`): on the default's arc, `sim statics`
prints the arc, which has no `rod` to build.
"""

import json
import math
import subprocess
import sys
import time

import numpy as np
from scipy.optimize import brentq

import elastica as ea

G = 9.80665

# (sPAM pressures, backbone pressure, payload): below wrinkling at a stiff backbone.
CASES = [
    ((0.0, 0.0, 0.0), 20000.0, 0.0),
    ((4000.0, 0.0, 0.0), 20000.0, 0.0),
    ((8000.0, 0.0, 0.0), 25000.0, 0.0),
    ((0.0, 6000.0, 0.0), 25000.0, 0.02),
    ((0.0, 3000.0, 6000.0), 30000.0, 0.0),
    ((5000.0, 5000.0, 0.0), 30000.0, 0.03),
    ((6000.0, 2000.0, 2000.0), 25000.0, 0.01),
    ((2000.0, 2000.0, 8000.0), 30000.0, 0.05),
    ((0.0, 0.0, 0.0), 30000.0, 0.05),
    ((16000.0, 0.0, 0.0), 30000.0, 0.0),
    ((0.0, 20000.0, 0.0), 30000.0, 0.02),
]
# PyElastica's elements (its shape error is second order in their length).
ELEMENTS = 32
# Wrinkled: the arm bent far at its working backbone pressure.
WRINKLED = [((12000.0, 0.0, 0.0), 10000.0, 0.0), ((0.0, 0.0, 10000.0), 8000.0, 0.02)]


def statics(binary, config, spam, backbone, load):
    cmd = [binary, *config, "sim", "statics", "--pressures", ",".join(str(p) for p in spam),
           "--backbone", str(backbone), "--load-kg", str(load), "--json"]
    return json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)


class Tendons(ea.NoForces):
    """sPAMs as tendons through a guide at every node, and the tip's weight."""

    def __init__(self, tensions, offsets, tip_weight, bend_matrix):
        super().__init__()
        self.tensions = np.asarray(tensions, dtype=float)
        self.offsets = np.asarray(offsets)  # in the material frame (d1, d2, d3)
        self.tip_weight = tip_weight
        self.bend_matrix = bend_matrix

    def loads(self, system):
        x = system.position_collection
        q = system.director_collection
        n = q.shape[2]
        frame = q[:, :, np.minimum(np.arange(n + 1), n - 1)]
        tension = self.tensions[:, None, None]
        # Each tendon's offset in the lab frame at each node, Q^T r: (tendon, xyz, node).
        arm = np.einsum("ijk,ti->tjk", frame, self.offsets)
        seg = np.diff(x[None] + arm, axis=2)
        t = seg / np.linalg.norm(seg, axis=1, keepdims=True)
        f = np.zeros_like(arm)
        f[:, :, 1:-1] = tension * (t[:, :, 1:] - t[:, :, :-1])
        f[:, :, -1] = -tension[:, :, 0] * t[:, :, -1]
        node_torque = np.cross(arm, f, axis=1).sum(axis=0)
        lab = 0.5 * (node_torque[:, :-1] + node_torque[:, 1:])
        lab[:, -1] += 0.5 * node_torque[:, -1]
        forces = f.sum(axis=0)
        forces[:, -1] += self.tip_weight
        return forces, np.einsum("ijk,jk->ik", q, lab)

    def apply_forces(self, system, time=0.0):
        forces, self.torques = self.loads(system)
        system.external_forces += forces

    def apply_torques(self, system, time=0.0):
        # PyElastica applies forces, then torques, on the same state.
        system.external_torques += self.torques
        # PyElastica's couple is B kappa / e^3 (kappa per rest length, e the voronoi dilatation):
        # an incompressible rod, whose I grows as it shortens. The backbone's EI is a law of its
        # pressure, not of its strain: B e^2 makes the couple EI times the deformed curvature.
        system.bend_matrix[:] = self.bend_matrix * system.voronoi_dilatation ** 2


class Simulator(ea.BaseSystemCollection, ea.Constraints, ea.Forcing, ea.Damping):
    pass


def elastica_shape(out, elements):
    """PyElastica's rest shape for softarm's rod: positions at softarm's points along the arc, the
    tendons' lengths, and when it came to rest.

    The clamp fixes the first node and the first element's frame, so that element cannot bend:
    the rod starts half an element inside the wall, where the missing half of its first voronoi
    domain lies, and the free arm is the rod's length beyond it (its error is then second order
    in the element's length, not first)."""
    rod_in = out["rod"]
    length = rod_in["rest_length_m"]
    dx = length / (elements - 0.5)
    ei = rod_in["bending_stiffness_nm2"]
    ea_n = rod_in["axial_stiffness_n"]
    radius = 2.0 * math.sqrt(ei / ea_n)
    area = math.pi * radius ** 2
    youngs = ea_n / area
    density = rod_in["arm_mass_kg"] / (area * length)
    sim = Simulator()
    rod = ea.CosseratRod.straight_rod(
        elements, np.array([0.0, 0.0, -0.5 * dx]), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]),
        elements * dx, radius, density, youngs_modulus=youngs, shear_modulus=youngs)
    sim.append(rod)
    sim.constrain(rod).using(ea.OneEndFixedBC, constrained_position_idx=(0,), constrained_director_idx=(0,))
    sim.add_forcing_to(rod).using(ea.GravityForces, acc_gravity=np.array([G, 0.0, 0.0]))
    d = rod_in["spam_offset_m"]
    offsets = [np.array([d * math.cos(a), d * math.sin(a), 0.0]) for a in rod_in["spam_angles_rad"]]
    tip = (rod_in["tip_mass_kg"] + out["load_kg"]) * G * np.array([1.0, 0.0, 0.0])
    sim.add_forcing_to(rod).using(Tendons, tensions=out["tension_n"], offsets=offsets, tip_weight=tip,
                                  bend_matrix=rod.bend_matrix.copy())
    dt = 2.0e-5
    sim.dampen(rod).using(ea.AnalyticalLinearDamper, uniform_damping_constant=30.0, time_step=dt)
    sim.finalize()
    stepper = ea.PositionVerlet()
    t = np.float64(0.0)
    for step in range(int(4.0 / dt)):
        t = stepper.step(sim, t, np.float64(dt))
        if step % 500 == 499 and t > 0.3 and np.abs(rod.velocity_collection).max() < 1e-5:
            break
    x = rod.position_collection.copy()
    frame = rod.director_collection[:, :, np.minimum(np.arange(elements + 1), elements - 1)]
    # The tendons from the wall (half an element along the rod) to the tip.
    lengths = []
    for r in offsets:
        path = x + np.einsum("ijk,i->jk", frame, r)
        lengths.append(float(np.linalg.norm(np.diff(path, axis=1), axis=0).sum() - 0.5 * dx))
    # Along the rest arc: node k at s = (k - 1/2) dx; softarm's points at s = j L / N.
    n = len(out["shape_m"]) - 1
    s_nodes = (np.arange(elements + 1) - 0.5) * dx
    s_ours = np.linspace(0.0, length, n + 1)
    at = np.array([np.interp(s_ours, s_nodes, x[i]) for i in range(3)])
    return at, lengths, float(t)


def comer_levy(kappa, wrinkling, wall_ei, film_ei):
    """Moment at curvature kappa of a membrane tube that wrinkles at `wrinkling`."""
    kappa_w = wrinkling / wall_ei
    if kappa <= kappa_w:
        return (wall_ei + film_ei) * kappa
    g = math.pi * kappa_w / kappa
    a = brentq(lambda a: math.sin(a) - a * math.cos(a) - g, 1e-9, math.pi)
    return film_ei * kappa + wrinkling * (a - math.sin(a) * math.cos(a)) / (math.sin(a) - a * math.cos(a))


def main():
    binary, config = sys.argv[1], sys.argv[2:]
    failures = []
    for spam, backbone, load in CASES:
        start = time.monotonic()
        out = statics(binary, config, spam, backbone, load)
        n = len(out["shape_m"]) - 1
        if out["wrinkled"] or not out["converged"]:
            failures.append(f"{spam} {backbone} {load}: softarm says wrinkled or unconverged")
            continue
        x, lengths, settled_at = elastica_shape(out, ELEMENTS)
        ours = np.array(out["shape_m"]).T
        theirs = x
        tip = float(np.linalg.norm(ours[:, -1] - theirs[:, -1]))
        rms = float(np.sqrt(np.mean(np.sum((ours - theirs) ** 2, axis=0))))
        tendon = max(abs(a - b) for a, b in zip(lengths, out["spam_length_m"]))
        print(f"case P={spam} Pb={backbone:.0f} load={load} kg: tip at {np.round(ours[:, -1], 4)} m, "
              f"PyElastica's {np.round(theirs[:, -1], 4)}: tip {tip * 1e3:.2f} mm, shape RMS {rms * 1e3:.2f} mm, "
              f"tendon length {tendon * 1e3:.2f} mm (rest at {settled_at:.2f} s, {time.monotonic() - start:.1f} s)")
        if tip > 0.002 or rms > 0.002 or tendon > 0.001:
            failures.append(f"{spam} {backbone} {load}: tip {tip * 1e3:.2f} mm, RMS {rms * 1e3:.2f} mm, tendon {tendon * 1e3:.2f} mm")
    for spam, backbone, load in WRINKLED:
        out = statics(binary, config, spam, backbone, load)
        rod = out["rod"]
        film = rod["film_bending_stiffness_nm2"]
        wall = rod["bending_stiffness_nm2"] - film
        radius = rod["radius_m"]
        weights = (rod["arm_mass_kg"] + rod["tip_mass_kg"] + load) * G
        plain = 0.5 * radius * (math.pi * backbone * radius ** 2 - sum(out["tension_n"]))
        wrinkled = 0
        worst = 0.0
        for kappa, moment, m_w in zip(out["curvature_per_m"], out["moment_nm"], out["wrinkling_moment_nm"]):
            if abs(m_w - plain) > 0.5 * radius * weights + 1e-12:
                failures.append(f"wrinkled {spam}: wrinkling moment {m_w} against the wall's {plain}")
            expected = comer_levy(kappa, m_w, wall, film)
            worst = max(worst, abs(moment - expected) / expected)
            wrinkled += kappa > m_w / wall
        print(f"wrinkled P={spam} Pb={backbone:.0f}: {wrinkled} of {len(out['moment_nm'])} sections past "
              f"wrinkling; worst moment against Comer and Levy {worst:.2e} (relative)")
        if not out["wrinkled"] or wrinkled == 0 or worst > 1e-6:
            failures.append(f"wrinkled {spam}: {wrinkled} sections wrinkled, worst {worst}")
    for f in failures:
        print("FAIL", f)
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
