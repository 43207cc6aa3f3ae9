#!/usr/bin/env python3
"""Fit Felis's polynomial musculotendon paths to the lumped Model 3 geometry, and write the
cat-leg body as a parameter overlay.

Reads  sim/params/anatomy/lumped-7.json   (derive_lumped.py: lumped values and the source
                                           geometry's lengths and moment arms on a grid)
Writes sim/params/anatomy/paths.json      (per muscle: the path polynomial and its fit error)
       sim/params/cat-leg.json             (the cat-leg body: physio-p10's controller and
                                           joints on Model 3's muscles, paths and tendons,
                                           with the force-length floor)
       docs/cat-leg/{floor,paths,tendons}-p10.json  (one structural step each, on physio-p10)

A one-joint muscle's length is a polynomial of degree 5 in its joint angle, a two-joint
muscle's of total degree 4 in its two angles, each expanded about Felis's neutral posture
and fitted by least squares to the lengths the source geometry gives over Felis's range.
The moment arms are the polynomial's derivatives (-dl/dq), so length and torque agree.
Standard library only; `--check` exits 1 if the file on disk differs.
"""
import json
import math
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.normpath(os.path.join(HERE, "..", ".."))
LUMPED = os.path.join(ROOT, "sim", "params", "anatomy", "lumped-7.json")
OUT = os.path.join(ROOT, "sim", "params", "anatomy", "paths.json")
NEUTRAL = {"hip": 65.0, "knee": 100.0, "ankle": 105.0}
DEGREE = {1: 5, 2: 4}


def exponents(n):
    d = DEGREE[n]
    if n == 1:
        return [(k,) for k in range(d + 1)]
    return [(i, j) for i in range(d + 1) for j in range(d + 1 - i)]


def solve(a, b):
    """Least squares by the normal equations, Gauss-Jordan with partial pivoting."""
    n = len(a[0])
    m = [[sum(r[i] * r[j] for r in a) for j in range(n)] + [sum(r[i] * y for r, y in zip(a, b))]
         for i in range(n)]
    for c in range(n):
        p = max(range(c, n), key=lambda r: abs(m[r][c]))
        m[c], m[p] = m[p], m[c]
        for r in range(n):
            if r != c:
                f = m[r][c] / m[c][c]
                m[r] = [x - f * y for x, y in zip(m[r], m[c])]
    return [m[i][n] / m[i][i] for i in range(n)]


def samples(mus):
    """(angles offset from neutral in rad, l_mt, arms) over the source grid."""
    joints = mus["geometry"]["joints"]
    if len(joints) == 1:
        t = mus["table_1d"][joints[0]]
        cols = t["columns"]
        rows = t["rows"]
        ang = [[(r[0] - NEUTRAL[joints[0]]) * math.pi / 180.0] for r in rows]
        li = cols.index("l_mt_m")
        ri = [cols.index(f"r_{j}_m") for j in joints]
    else:
        t = mus["table_2d"]
        cols = t["columns"]
        rows = t["rows"]
        ang = [[(r[k] - NEUTRAL[j]) * math.pi / 180.0 for k, j in enumerate(joints)] for r in rows]
        li = cols.index("l_mt_m")
        ri = [cols.index(f"r_{j}_m") for j in joints]
    return joints, ang, [r[li] for r in rows], [[r[i] for i in ri] for r in rows]


def evaluate(terms, d):
    l = 0.0
    arms = [0.0] * len(d)
    for t in terms:
        e, c = t[:-1], t[-1]
        l += c * math.prod(x ** k for x, k in zip(d, e))
        for j in range(len(d)):
            if e[j] > 0:
                arms[j] -= c * e[j] * d[j] ** (e[j] - 1) * math.prod(
                    x ** k for i, (x, k) in enumerate(zip(d, e)) if i != j)
    return l, arms


def fit(mus):
    joints, ang, l, arms = samples(mus)
    ex = exponents(len(joints))
    a = [[math.prod(x ** k for x, k in zip(d, e)) for e in ex] for d in ang]
    c = solve(a, l)
    terms = [[float(k) for k in e] + [float(f"{ci:.10g}")] for e, ci in zip(ex, c)]
    err_l = max(abs(evaluate(terms, d)[0] - y) for d, y in zip(ang, l))
    err_r = max(abs(evaluate(terms, d)[1][j] - r[j]) for d, r in zip(ang, arms)
                for j in range(len(joints)))
    return joints, terms, err_l, err_r


def build():
    lumped = json.load(open(LUMPED))
    out = {"description": "Polynomial musculotendon paths of Felis's seven muscles, fitted by "
                          "docs/anatomy/fit_paths.py to the lumped Model 3 geometry "
                          "(lumped-7.json); do not edit.",
           "degree": {"one_joint": DEGREE[1], "two_joint_total": DEGREE[2]},
           "muscles": {}}
    for mus in lumped["muscles"]:
        joints, terms, err_l, err_r = fit(mus)
        out["muscles"][mus["name"]] = {
            "joints": joints,
            "center_deg": [NEUTRAL[j] for j in joints],
            "terms": terms,
            "max_error_l_mt_m": float(f"{err_l:.3g}"),
            "max_error_arm_m": float(f"{err_r:.3g}"),
        }
    return out


SOURCE_REF = ("Prilutsky-lab cat hind-limb Model 3 (Prilutsky et al. 2016; Rahmati et al. 2025, "
              "J Physiol 603:447), lumped by docs/anatomy/derive_lumped.py")
FLOOR = {
    "x_min": {"value": 0.5, "source": "fallback", "ref": (
        "End of the ascending limb: zero active force where the thick filaments meet the "
        "Z-discs, 1.27 um in frog (Gordon, Huxley & Julian 1966, J Physiol 184:170), about "
        "0.55 of the cat's optimal sarcomere length from its myofilament lengths (Herzog, "
        "Kamal & Clarke 1992, J Biomech 25:945); 0.4-0.5 in issue 29. 0.5 keeps the wider end.")},
    "width": {"value": 0.25, "source": "gap", "ref": (
        "Felis's choice: a smoothstep from zero at x_min to the unchanged Brown-Scott-Loeb "
        "curve at x_min + width = 0.75 (C1, so the integrator sees no kink).")},
}
TENDON = {
    "kt": {"value": 35.0, "source": "fallback", "ref": (
        "De Groote et al. 2016, Ann Biomed Eng 44:2922, tendon curve stiffness (strain 4.9 % "
        "at fmax)")},
    "fibre_damping": {"value": 0.0127, "source": "fallback", "ref": (
        "Millard et al. 2013, J Biomech Eng 135:021005: damping 0.1 of fmax per Vmax, here "
        "per optimal length per second: 0.1 / 7.88")},
}


def lit(value, ref):
    return {"value": float(f"{value:.6g}"), "source": "fallback", "ref": ref}


def muscles(lumped, paths, with_paths):
    """The overrides of the seven muscles: Model 3's strength and architecture, and its path
    (or, with constant arms, only its tendon)."""
    out = {}
    for m in lumped["muscles"]:
        name = m["name"]
        members = "+".join(x["name"] for x in m["members"])
        if with_paths:
            p = paths["muscles"][name]
            out[f"body.muscles.{name}"] = {
                "fmax": lit(m["fmax_N"], f"{SOURCE_REF}: {members}, PCSA x 22.555 N/cm2"),
                "length": lit(m["LF0_m"], f"{SOURCE_REF}: {members} LF0"),
                "tendon_slack": lit(m["LT0_m"], f"{SOURCE_REF}: {members} LT0"),
                "pennation_deg": lit(math.degrees(m["pennation_rad"]),
                                     f"{SOURCE_REF}: {members} pennation"),
                "path": {"ref": (f"{SOURCE_REF}: {members} geometry, fitted by "
                                 "docs/anatomy/fit_paths.py (sim/params/anatomy/paths.json)"),
                         "joints": p["joints"], "center_deg": p["center_deg"],
                         "terms": p["terms"]},
            }
        else:
            out[f"body.muscles.{name}.tendon_slack"] = lit(
                m["LT0_m"], f"{SOURCE_REF}: {members} LT0")
    return out


def overlay(name, description, overrides, base="physio-p10"):
    return {"name": name, "description": description, "base": base,
            "overrides": overrides}


# The muscles the sensory neurons read by length (Table 3: x_IP, x_AB; Table 5: x_PB, x_VL)
# and by force (f_VL, f_Sol, f_Gas).
LENGTH_READ = ["IP", "AB", "PB", "VL"]
FORCE_READ = ["VL", "Gas", "Sol"]


def calibration(lumped, paths):
    """The afferents' calibration of cat-leg-cal, by one rule: each sensor reads, at Felis's
    neutral posture, what it read on the paper's body (spec.json's x0 and fmax, the middle
    of their fallback ranges). Length: offset = x0_spec - x_neutral (Model 3's fibre at the
    neutral posture, tendon at slack); force: gain = fmax_spec / fmax."""
    spec = json.load(open(os.path.join(ROOT, "sim", "params", "spec.json")))["body"]["muscles"]
    by_name = {m["name"]: m for m in lumped["muscles"]}
    afferents = {}
    for name in LENGTH_READ:
        m, p = by_name[name], paths["muscles"][name]
        l_mt = next(t[-1] for t in p["terms"] if not any(t[:-1]))
        x = (l_mt - m["LT0_m"]) / math.cos(m["pennation_rad"]) / m["LF0_m"]
        x0 = spec[name]["x0"]["value"]
        afferents.setdefault(name, {})["length_offset"] = {
            "value": float(f"{x0 - x:.6g}"), "source": "gap",
            "ref": (f"x0 {x0} of the paper's body (spec.json) minus Model 3's x_{name} "
                    f"{x:.4f} at the neutral posture: the sensor reads there what it read on "
                    "the paper's body (docs/anatomy/fit_paths.py)")}
    for name in FORCE_READ:
        f0, f = spec[name]["fmax"]["value"], by_name[name]["fmax_N"]
        afferents.setdefault(name, {})["force_gain"] = {
            "value": float(f"{f0 / f:.6g}"), "source": "gap",
            "ref": (f"fmax {f0} N of the paper's body (spec.json) over Model 3's {f:.2f} N: "
                    "the same activation gives the sensor the newtons it gave on the paper's "
                    "body (docs/anatomy/fit_paths.py)")}
    out = {"controller.afferents": afferents}
    out["controller.moss.synergies.ST.feedforward.Gas"] = {
        "value": 0.0, "source": "gap",
        "ref": ("Table 6's stance row is damaged in our copy (leg-controller spec s3); 0 is "
                "the reading of the other sets. Named so that a search can free it: Model 3's "
                "soleus (10.5 N) cannot carry the ankle, its gastrocnemius can")}
    return out


def sets(paths):
    lumped = json.load(open(LUMPED))
    floor = {"body.muscle_model.fl_floor": FLOOR}
    tendon = {"body.muscle_model.tendon": TENDON}
    return {
        os.path.join(ROOT, "sim", "params", "cat-leg.json"): overlay(
            "cat-leg",
            "The cat's leg (issue 29), untuned: physio-p10's controller, joints and trunk on "
            "the seven muscles of the Prilutsky-lab Model 3 (strength, fibre and tendon "
            "lengths, pennation, paths), series-elastic tendons and the force-length floor.",
            {**floor, **tendon, **muscles(lumped, paths, True)}),
        os.path.join(ROOT, "sim", "params", "cat-leg-cal.json"): overlay(
            "cat-leg-cal",
            "cat-leg with its afferents calibrated by one rule (issue 29): every length and "
            "force sensor of the NPG and MOSS reads at the neutral posture what it read on the "
            "paper's body; untuned.",
            calibration(lumped, paths), base="cat-leg"),
        os.path.join(ROOT, "sim", "params", "floor-p10.json"): overlay(
            "floor-p10",
            "physio-p10 with the force-length floor and nothing else changed (issue 29 step "
            "1): active force zero below 0.5 optimal lengths, joining the BSL curve at 0.75; "
            "untuned, the base of the fourth cat-leg search.",
            floor),
        os.path.join(ROOT, "docs", "cat-leg", "paths-p10.json"): overlay(
            "physio-p10+paths",
            "Diagnostic (issue 29): physio-p10 on Model 3's muscles and paths, rigid tendons, "
            "no force-length floor.",
            muscles(lumped, paths, True)),
        os.path.join(ROOT, "docs", "cat-leg", "tendons-p10.json"): overlay(
            "physio-p10+tendons",
            "Diagnostic (issue 29): physio-p10 with series-elastic tendons of Model 3's slack "
            "lengths on its own constant arms, no force-length floor.",
            {**tendon, **muscles(lumped, paths, False)}),
    }


def main():
    paths = build()
    files = {OUT: paths, **sets(paths)}
    check = "--check" in sys.argv[1:]
    stale = []
    for path, obj in files.items():
        text = json.dumps(obj, indent=1) + "\n"
        if check:
            if not (os.path.exists(path) and open(path).read() == text):
                stale.append(os.path.relpath(path, ROOT))
        else:
            open(path, "w").write(text)
    if check:
        print("stale: " + ", ".join(stale) if stale else "all current")
        sys.exit(1 if stale else 0)
    for name, m in paths["muscles"].items():
        print(f"{name}: max error l_mt {1e3 * m['max_error_l_mt_m']:.3f} mm, "
              f"arm {1e3 * m['max_error_arm_m']:.3f} mm")


if __name__ == "__main__":
    main()
