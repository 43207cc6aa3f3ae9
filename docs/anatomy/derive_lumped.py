#!/usr/bin/env python3
"""Lump the Prilutsky-lab cat hind-limb "Model 3" muscles into Felis's seven muscles.

Reads  sim/params/anatomy/model3-source.json   (verbatim source values)
Writes sim/params/anatomy/lumped-7.json        (lumped parameters, geometry, lookup tables)
       sim/params/anatomy/cat-kinematics.json  (measured joint-angle cycle, Felis convention)

Standard library only.  `python3 docs/anatomy/derive_lumped.py --check` regenerates in
memory and exits 1 if the files on disk differ (or if the source validation fails).
See docs/anatomy/README.md for the equations and conventions.
"""
import json
import math
import os
import sys

PI = math.pi
DEG = PI / 180.0
HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.normpath(os.path.join(HERE, "..", ".."))
SRC = os.path.join(ROOT, "sim", "params", "anatomy", "model3-source.json")
OUT_LUMPED = os.path.join(ROOT, "sim", "params", "anatomy", "lumped-7.json")
OUT_KIN = os.path.join(ROOT, "sim", "params", "anatomy", "cat-kinematics.json")

# Felis's muscles: source members, and the Felis joints each spans (proximal first).
GROUPS = [
    ("IP", ["IP"], ["hip"], "hip flexor (monoarticular)"),
    ("AB", ["BFA"], ["hip"], "hip extensor (monoarticular): anterior biceps femoris"),
    ("PB", ["BFP"], ["hip", "knee"], "hip extensor + knee flexor: posterior biceps femoris"),
    ("VL", ["VL", "VM"], ["knee"], "knee extensor (monoarticular vasti; VI pooled in source)"),
    ("Gas", ["LG", "MG"], ["knee", "ankle"], "knee flexor + ankle extensor: gastrocnemius"),
    ("TA", ["TA"], ["ankle"], "ankle flexor (monoarticular)"),
    ("Sol", ["SO"], ["ankle"], "ankle extensor (monoarticular)"),
]
UNMAPPED = {
    "RF": "biarticular hip flexor + knee extensor: no Felis muscle has this action pair; "
          "adding it to VL would add knee-extensor force whose hip flexion moment is lost",
    "SAM": "biarticular hip flexor + knee flexor (medial sartorius): opposite hip action to PB",
}
# Source joint of each Felis joint; the biarticular muscles' segment between joints.
NEUTRAL = {"hip": 65.0, "knee": 100.0, "ankle": 105.0}      # Felis convention, deg
RANGE = {"hip": (15, 125), "knee": (40, 155), "ankle": (50, 160)}  # Felis convention, deg
GRID_STEP = 5


def acos_c(x):
    return math.acos(max(-1.0, min(1.0, x)))


# ---------------------------------------------------------------- source path model
def mono_length(g, a):
    """One-joint path (MTOneJoint_JointAngles, reconstructed). a: source joint angle, rad.

    Returns (L, branch).  Wrap angle theta >= 0: origin tangent + arc + insertion tangent.
    Otherwise the straight line between origin (a1, phi1) in the proximal-segment frame and
    insertion (a2, phi2) in the distal-segment frame, the distal frame turned by n*a.
    """
    a1, a2, p1, p2 = g["a1"], g["a2"], g["phi1"], g["phi2"]
    r, f, n = g["R1"], g["f1"], g["n1"]
    beta1 = f * acos_c(r / a1) + p1
    beta2 = -f * acos_c(r / a2) + p2
    theta = abs(f - n) * PI + f * n * (a - n * (beta1 - beta2))
    if theta >= 0:
        return (math.sqrt(max(0.0, a1 * a1 - r * r)) + r * theta
                + math.sqrt(max(0.0, a2 * a2 - r * r))), "wrap"
    return math.sqrt(a1 * a1 + a2 * a2 - 2 * a1 * a2 * math.cos(p2 + n * a - p1)), "straight"


def two_length(g, a, b, ls):
    """Two-joint path: MTTwoJoints_JointAngles.m / route_two_joint_muscle.py, verbatim cases.

    a, b: proximal and distal source joint angles (rad); ls: distance between the joints (m).
    """
    a1, a2, p1, p2 = g["a1"], g["a2"], g["phi1"], g["phi2"]
    r1, r2, f1, f2, n1, n2 = g["R1"], g["R2"], g["f1"], g["f2"], g["n1"], g["n2"]
    beta1 = f1 * acos_c(r1 / a1) + p1
    beta2 = -f2 * acos_c(r2 / a2) + p2
    h1 = math.sqrt(ls * ls - (f1 * r1 - f2 * r2) ** 2)
    rho1 = -f1 * acos_c((r2 * r2 + h1 * h1 - r1 * r1 - ls * ls) / (-2 * r1 * ls))
    rho2 = f2 * acos_c((r1 * r1 + h1 * h1 - r2 * r2 - ls * ls) / (-2 * r2 * ls))
    t1 = abs(f1 - n1) * PI + f1 * n1 * (a - n1 * (beta1 - rho1))
    t2 = abs(f2 - n2) * PI + f2 * n2 * (b + n2 * (beta2 - rho2))
    if t1 >= 0 and t2 >= 0:
        return (math.sqrt(max(0.0, a1 * a1 - r1 * r1)) + r1 * t1 + h1 + r2 * t2
                + math.sqrt(max(0.0, a2 * a2 - r2 * r2))), "wrap-wrap"
    if t1 < 0 and t2 >= 0:
        h4 = math.sqrt(ls * ls + a1 * a1 - 2 * a1 * ls * math.cos(a - n1 * p1))
        rm = f2 * abs(f1 * acos_c((a1 * a1 - ls * ls - h4 * h4) / (-2 * ls * h4))
                      + f2 * acos_c(r2 / h4))
        tm = abs(f2 - n2) * PI + f2 * n2 * (b + n2 * (beta2 - rm))
        return (math.sqrt(h4 * h4 - r2 * r2) + r2 * tm
                + math.sqrt(max(0.0, a2 * a2 - r2 * r2))), "straight-wrap"
    if t1 >= 0 and t2 < 0:
        h5 = math.sqrt(ls * ls + a2 * a2 - 2 * a2 * ls * math.cos(b + n2 * p2))
        rm = -f1 * abs(f1 * acos_c((a2 * a2 - ls * ls - h5 * h5) / (-2 * ls * h5))
                       + f2 * acos_c(r1 / h5))
        tm = abs(f1 - n1) * PI + f1 * n1 * (a - n1 * (beta1 - rm))
        return (math.sqrt(max(0.0, a1 * a1 - r1 * r1)) + r1 * tm
                + math.sqrt(h5 * h5 - r1 * r1)), "wrap-straight"
    h6 = a1 * math.cos(PI - a + n1 * p1)
    h7 = a2 * math.cos(PI - b - n2 * p2)
    return math.sqrt((f1 * math.sqrt(max(0.0, a1 * a1 - h6 * h6))
                      - f2 * math.sqrt(max(0.0, a2 * a2 - h7 * h7))) ** 2
                     + (ls + h6 + h7) ** 2), "straight-straight"


class Path:
    """A lumped muscle's path as a function of the Felis joint angles (rad)."""

    def __init__(self, geom, joints, ls, offset, delta):
        self.g, self.joints, self.ls, self.offset, self.delta = geom, joints, ls, offset, delta

    def source_angles(self, q):
        """Felis angles (dict joint -> rad) to the source angles of the spanned joints."""
        return [q[j] + (self.delta if j == "hip" else 0.0) for j in self.joints]

    def length(self, q):
        s = self.source_angles(q)
        if len(s) == 1:
            L, br = mono_length(self.g, s[0])
        else:
            L, br = two_length(self.g, s[0], s[1], self.ls)
        return L + self.offset, br

    def arm(self, q, joint, h=1e-6):
        """Moment arm r = -dL/dtheta (m, extension positive), central difference;
        one-sided, inside the branch of q, where the path model switches branch."""
        L0, b0 = self.length(q)
        qp, qm = dict(q), dict(q)
        qp[joint] += h
        qm[joint] -= h
        Lp, bp = self.length(qp)
        Lm, bm = self.length(qm)
        if bp == b0 and bm == b0:
            return -(Lp - Lm) / (2 * h)
        if bp == b0:
            return -(Lp - L0) / h
        return -(L0 - Lm) / h


def rnd(x, n=9):
    return float(round(x, n))


# ---------------------------------------------------------------- derivation
def derive(src):
    m3 = src["model3_parameters"]
    by_name = {m["name"]: m for m in m3["muscles"]}
    seg = m3["segments"]
    ls = {"hip-knee": seg["Thigh"]["length_m"], "knee-ankle": seg["Shank"]["length_m"]}
    ta_offset = src["ta_constant_length"]["constant_m"]
    rep = src["representative_trial"]
    q_pe = rep["q_pe_rad"]
    delta_deg = sum(q_pe) / len(q_pe) / DEG  # pelvis line above the (level) spine

    def path_of(name, joints, delta):
        g = by_name[name]["geometry"]
        span = ls["hip-knee"] if joints == ["hip", "knee"] else ls["knee-ankle"]
        off = ta_offset if name == "TA" else 0.0
        return Path(g, joints, span, off, delta)

    # --- validation: source MaxMTLengthGenericCat over the source's representative trial
    joints_of = {"IP": ["hip"], "BFA": ["hip"], "VL": ["knee"], "VM": ["knee"],
                 "TA": ["ankle"], "SO": ["ankle"], "RF": ["hip", "knee"],
                 "BFP": ["hip", "knee"], "SAM": ["hip", "knee"],
                 "LG": ["knee", "ankle"], "MG": ["knee", "ankle"]}
    mx = src["max_mt_length_generic_cat_m"]
    validation = []
    for name, ref in zip(mx["muscles"], mx["values"]):
        p = path_of(name, joints_of[name], 0.0)  # source angles used directly
        best, where = -1.0, None
        for i in range(len(q_pe)):
            q = {"hip": rep["HIPa_deg"][i] * DEG, "knee": rep["KNEa_deg"][i] * DEG,
                 "ankle": rep["ANKa_deg"][i] * DEG}
            L, br = p.length(q)
            if L > best:
                best, where = L, (i, br)
        validation.append({"muscle": name, "max_l_mt_m": rnd(best), "source_m": ref,
                           "diff_m": float("%.3g" % (best - ref)), "sample": where[0],
                           "branch": where[1]})
    worst = max(abs(v["diff_m"]) for v in validation)
    if worst > 1e-6:
        raise SystemExit("path model does not reproduce the source MaxMTLength (%.3g m)" % worst)

    # --- specific tension: FM_max/PCSA of the muscles whose FM_max is their own
    pooled = {"VL", "VM", "LG", "MG"}  # rows repeat the pooled group FM_max and Mass
    ratios = [by_name[n]["mechanics"]["FM_max_N"] / by_name[n]["mechanics"]["PCSA_cm2"]
              for n in by_name if n not in pooled]
    sigma = sum(ratios) / len(ratios)
    if max(ratios) - min(ratios) > 1e-3 * sigma:
        raise SystemExit("specific tension not uniform across unpooled muscles")
    for a, b in (("VL", "VM"), ("LG", "MG")):
        grp = (by_name[a]["mechanics"]["PCSA_cm2"] + by_name[b]["mechanics"]["PCSA_cm2"]) * sigma
        if abs(grp - by_name[a]["mechanics"]["FM_max_N"]) > 1e-3 * grp:
            raise SystemExit("pooled FM_max of %s/%s is not the group PCSA x sigma" % (a, b))

    def fmax_of(n):
        return by_name[n]["mechanics"]["PCSA_cm2"] * sigma

    neutral = {j: NEUTRAL[j] * DEG for j in NEUTRAL}
    kin = kinematics(src, delta_deg)
    cyc = [{"hip": h * DEG, "knee": k * DEG, "ankle": a * DEG}
           for h, k, a in zip(kin["cycle"]["hip_deg"], kin["cycle"]["knee_deg"],
                              kin["cycle"]["ankle_deg"])]

    lumped = []
    for felis, members, joints, role in GROUPS:
        fm = {n: fmax_of(n) for n in members}
        total = sum(fm.values())

        def wmean(key, scale=1.0):
            return sum(fm[n] * by_name[n]["mechanics"][key] for n in members) / total * scale

        largest = max(members, key=lambda n: fm[n])
        geom = by_name[largest]["geometry"]
        identical = all(by_name[n]["geometry"] == geom for n in members)
        p = path_of(largest, joints, delta_deg * DEG)
        lf0 = wmean("LF0_mm", 1e-3)
        lt0 = wmean("LT0_mm", 1e-3)
        pa = wmean("PA_rad")
        vmax = wmean("Vmax_m_per_s")
        l_n, br_n = p.length(neutral)
        entry = {
            "name": felis,
            "role": role,
            "members": [{"name": n, "fmax_N": rnd(fm[n], 6),
                         "FM_max_N_source_row": by_name[n]["mechanics"]["FM_max_N"],
                         "PCSA_cm2": by_name[n]["mechanics"]["PCSA_cm2"]} for n in members],
            "fmax_N": rnd(total, 6),
            "fmax_along_tendon_N": rnd(total * math.cos(pa), 6),
            "LF0_m": rnd(lf0), "LT0_m": rnd(lt0), "pennation_rad": rnd(pa),
            "Vmax_m_per_s": rnd(vmax), "Vmax_LF0_per_s": rnd(vmax / lf0, 6),
            "geometry": {
                "from_member": largest,
                "members_share_identical_geometry": identical,
                "joints": joints,
                "source_params": {k: geom[k] for k in geom if geom[k] is not None},
                "segment_between_joints_m": p.ls if len(joints) == 2 else None,
                "constant_length_m": p.offset,
                "hip_source_angle_is_felis_plus_deg": rnd(delta_deg, 6) if "hip" in joints else None,
            },
            "at_neutral": {
                "felis_deg": {j: NEUTRAL[j] for j in joints},
                "l_mt_m": rnd(l_n), "branch": br_n,
                "moment_arm_m": {j: rnd(p.arm(neutral, j)) for j in joints},
                "lf_over_LF0_rigid_tendon": rnd((l_n - lt0) / math.cos(pa) / lf0, 6),
            },
        }
        # ranges over the measured walking cycle (simultaneous joint angles)
        arms = {j: [p.arm(q, j) for q in cyc] for j in joints}
        lens = [p.length(q)[0] for q in cyc]
        entry["walking_cycle"] = {
            "cycle": "Ted_046 measured cycle, simultaneous angles (cat-kinematics.json)",
            "moment_arm_m": {j: [rnd(min(arms[j])), rnd(max(arms[j]))] for j in joints},
            "l_mt_m": [rnd(min(lens)), rnd(max(lens))],
            "lf_over_LF0_rigid_tendon": [rnd((min(lens) - lt0) / math.cos(pa) / lf0, 6),
                                          rnd((max(lens) - lt0) / math.cos(pa) / lf0, 6)],
        }
        # 1-D tables: one joint swept over Felis's range, the others at neutral
        tables = {}
        for j in joints:
            rows = []
            for deg in range(RANGE[j][0], RANGE[j][1] + 1, GRID_STEP):
                q = dict(neutral)
                q[j] = deg * DEG
                L, br = p.length(q)
                rows.append([deg, rnd(L), rnd(p.arm(q, j))] + [rnd(p.arm(q, k)) for k in joints
                                                               if k != j] + [br])
            other = [k for k in joints if k != j]
            tables[j] = {"columns": ["felis_%s_deg" % j, "l_mt_m", "r_%s_m" % j]
                         + ["r_%s_m" % k for k in other] + ["branch"],
                         "others_at_neutral_deg": {k: NEUTRAL[k] for k in other},
                         "rows": rows}
        entry["table_1d"] = tables
        if len(joints) == 2:
            j1, j2 = joints
            rows = []
            for d1 in range(RANGE[j1][0], RANGE[j1][1] + 1, GRID_STEP):
                for d2 in range(RANGE[j2][0], RANGE[j2][1] + 1, GRID_STEP):
                    q = dict(neutral)
                    q[j1], q[j2] = d1 * DEG, d2 * DEG
                    L, br = p.length(q)
                    rows.append([d1, d2, rnd(L), rnd(p.arm(q, j1)), rnd(p.arm(q, j2)), br])
            entry["table_2d"] = {"columns": ["felis_%s_deg" % j1, "felis_%s_deg" % j2, "l_mt_m",
                                             "r_%s_m" % j1, "r_%s_m" % j2, "branch"],
                                 "rows": rows}
        lumped.append(entry)

    unmapped = []
    for n, why in UNMAPPED.items():
        unmapped.append({"name": n, "why": why, "fmax_N": rnd(fmax_of(n), 6),
                         "at_neutral_moment_arm_m": {
                             j: rnd(path_of(n, ["hip", "knee"], delta_deg * DEG).arm(neutral, j))
                             for j in ("hip", "knee")}})

    th, sh, fo, dg = seg["Thigh"], seg["Shank"], seg["Foot"], seg["Digits"]
    fd_mass = fo["mass_kg"] + dg["mass_kg"]
    fd_com = (fo["mass_kg"] * fo["com_from_proximal_m"]
              + dg["mass_kg"] * (fo["length_m"] + dg["com_from_proximal_m"])) / fd_mass
    segments = {
        "note": "Reference (generic) cat of Model 3. Inertia about the segment COM; the source "
                "states its unit as an assumption: " + m3["inertia_unit_assumption"],
        "thigh": th, "shank": sh, "foot_tarsals_metatarsals": fo, "digits": dg,
        "foot_plus_digits_collinear": {"length_m": rnd(fo["length_m"] + dg["length_m"]),
                                       "mass_kg": rnd(fd_mass),
                                       "com_from_proximal_m": rnd(fd_com)},
        "pelvis": seg["Pelvis"], "trunk": seg["Trunk"],
    }
    out = {
        "description": "Felis's seven hind-limb muscles lumped from Prilutsky-lab cat hind-limb "
                       "Model 3 (see docs/anatomy/README.md). Generated by "
                       "docs/anatomy/derive_lumped.py from model3-source.json; do not edit.",
        "source": src["header"]["repository"],
        "citation": src["header"]["licence"],
        "units": "m, N, rad unless a key says _deg; moment arms signed, extension positive "
                 "(r = -dl_mt/dtheta); Felis joint angles in deg in the tables",
        "conventions": {
            "felis": "hip theta1 = angle from the spine's forward direction to the thigh; "
                     "knee theta2 = inner thigh-shank angle; ankle theta3 = inner shank-foot "
                     "angle; all grow on extension",
            "source": "HIPa = q_pe - q_th (pelvis line hip->lumbosacral vs thigh), KNEa = pi + "
                      "q_sh - q_th, ANKa = pi + q_sh - q_fo (segment angles CCW from the "
                      "forward horizontal); all grow on extension",
            "mapping": {"hip": "HIPa = theta1 + delta", "knee": "KNEa = theta2",
                        "ankle": "ANKa = theta3"},
            "delta_deg": rnd(delta_deg, 6),
            "delta_basis": "mean pelvis-line inclination q_pe over the source's representative "
                           "trial (range %.1f..%.1f deg), assuming Felis's spine is level"
                           % (min(q_pe) / DEG, max(q_pe) / DEG),
        },
        "specific_tension_N_per_cm2": rnd(sigma, 6),
        "lumping_rule": "fmax = sum of PCSA x specific tension (= FM_max of unpooled rows; the "
                        "VL/VM and LG/MG rows each repeat their group's FM_max, which is not "
                        "summed); LF0, LT0, pennation, Vmax: fmax-weighted means; geometry: that "
                        "of the largest member by fmax (members of every group here share "
                        "identical source geometry, so this is exact)",
        "muscles": lumped,
        "unmapped_source_muscles": unmapped,
        "segments": segments,
        "source_validation": {
            "what": "max l_mt over the source's representative trial vs source "
                    "MaxMTLengthGenericCat (original_numeric_tables.json)",
            "max_abs_diff_m": float("%.3g" % worst), "rows": validation},
    }
    return out, kin


def kinematics(src, delta_deg):
    ref = src["reference_cycle_Ted_046"]
    info = ref["trial_info"]
    hip = [-q / DEG for q in ref["RH_measured_hip_native_rad"]]
    knee = [(PI + q) / DEG for q in ref["RH_measured_knee_native_rad"]]
    ankle = [(PI - q) / DEG for q in ref["RH_measured_ankle_native_rad"]]
    period = info["CycleTime"]
    x0, x1 = ref["hip_x_m_first_last"]
    # pelvis pitch excursion: integrate the angular velocity, remove the linear drift
    w = ref["pelvis_angular_velocity_rad_per_s"]
    dt = period / (len(w) - 1)
    ang = [0.0]
    for i in range(1, len(w)):
        ang.append(ang[-1] + 0.5 * (w[i - 1] + w[i]) * dt)
    drift = ang[-1]
    ang = [a - drift * i / (len(w) - 1) for i, a in enumerate(ang)]
    swing_end = (info["pcFrame"] - info["bFrame"]) / (info["eFrame"] - info["bFrame"])
    rep = src["representative_trial"]

    def rom(v):
        return {"min": rnd(min(v), 3), "max": rnd(max(v), 3), "rom": rnd(max(v) - min(v), 3)}

    cyc = {
        "phase": ref["phase"],
        "hip_deg": [rnd(h - delta_deg, 4) for h in hip],
        "knee_deg": [rnd(k, 4) for k in knee],
        "ankle_deg": [rnd(a, 4) for a in ankle],
        "hip_source_HIPa_deg": [rnd(h, 4) for h in hip],
    }
    return {
        "description": "Measured cat hind-limb joint-angle cycle in Felis convention, for "
                       "held-out validation only. Generated by docs/anatomy/derive_lumped.py.",
        "source": src["header"]["repository"] + " Data/Experimental_Reference_Data/"
                  "Joint_Kinematics/joint_q.tsv (RH_measured), INPUT_PROVENANCE.json",
        "citation": src["header"]["licence"],
        "trial": {k: info[k] for k in ("id", "Cat", "Date", "Trial", "Cycle", "Limb",
                                       "mass_kg", "hindlimb_length_m", "experimental_condition")},
        "conversion": "source theta_H = (-q_hip, pi + q_knee, pi - q_ankle) [model_methods eq. "
                      "20]; Felis hip = HIPa - delta, knee = KNEa, ankle = ANKa",
        "delta_deg": rnd(delta_deg, 6),
        "phase_convention": "phase 0 = bFrame = lift-off (swing onset); paw contact at "
                            "pcFrame; phase 1 = eFrame = next lift-off. The row at phase 1 is "
                            "not equal to the row at phase 0 (seam in the source cycle).",
        "swing_phase": [0.0, rnd(swing_end, 6)],
        "stance_phase": [rnd(swing_end, 6), 1.0],
        "duty_factor": info["DF"],
        "period_s": period,
        "stride_length_m": rnd(x1 - x0, 6),
        "speed_m_per_s": rnd((x1 - x0) / period, 6),
        "pelvis_pitch_excursion_deg": rnd((max(ang) - min(ang)) / DEG, 3),
        "pelvis_note": "The hip column is pelvis-relative (constant delta). The pelvis pitches "
                       "by the excursion above during the cycle; its mean for this trial is "
                       "not in the source tables, so the thigh angle against a level spine is "
                       "uncertain by about half that excursion.",
        "rom_deg": {"hip": rom(cyc["hip_deg"]), "knee": rom(cyc["knee_deg"]),
                    "ankle": rom(cyc["ankle_deg"])},
        "cycle": cyc,
        "second_trial": {
            "what": "the source's representative test trial (Results_Function.m); cat and "
                    "timing not identified in the source; pelvis angle known, so hip is also "
                    "given against the horizontal (theta1 with a level spine = HIPa - q_pe)",
            "rom_deg": {
                "hip": rom([h - delta_deg for h in rep["HIPa_deg"]]),
                "hip_vs_horizontal": rom([h - q / DEG for h, q in
                                          zip(rep["HIPa_deg"], rep["q_pe_rad"])]),
                "knee": rom(rep["KNEa_deg"]), "ankle": rom(rep["ANKa_deg"])},
        },
    }


def dumps(obj):
    return json.dumps(obj, indent=1, sort_keys=False) + "\n"


def main():
    check = "--check" in sys.argv[1:]
    with open(SRC) as fh:
        src = json.load(fh)
    lumped, kin = derive(src)
    outputs = {OUT_LUMPED: dumps(lumped), OUT_KIN: dumps(kin)}
    bad = []
    for path, text in outputs.items():
        if check:
            try:
                with open(path) as fh:
                    if fh.read() != text:
                        bad.append(path)
            except FileNotFoundError:
                bad.append(path)
        else:
            with open(path, "w") as fh:
                fh.write(text)
    if bad:
        sys.stderr.write("out of date: %s\n" % ", ".join(bad))
        sys.exit(1)
    for m in lumped["muscles"]:
        n = m["at_neutral"]
        print("%-4s fmax %7.2f N  LF0 %.4f  LT0 %.4f  PA %.3f  l_mt %.4f  r %s" % (
            m["name"], m["fmax_N"], m["LF0_m"], m["LT0_m"], m["pennation_rad"], n["l_mt_m"],
            {j: round(v * 1000, 2) for j, v in n["moment_arm_m"].items()}))


if __name__ == "__main__":
    main()
