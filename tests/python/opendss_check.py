#!/usr/bin/env python3
"""Solve a `resync plant` export in OpenDSS and compare it with the model's steady state.

    python opendss_check.py DIR [--tol-v-pct 0.5] [--tol-angle-deg 0.5]

DIR holds what `resync plant --out DIR` wrote: `network.dss` (solved here with dss-python,
`from dss import DSS`), `steady.json` (the model's settled state) and `network.json` (the buses'
nominal voltages and the DGs' terminal buses). Every bus of steady.json is compared (OpenDSS
lowercases bus names), and every DG terminal: |dV| in percent of the bus's nominal voltage,
|d angle| in degrees. Per-unit values are taken against the plant's own kv (the volts OpenDSS
solved, over kv*1000/sqrt(3)), so OpenDSS's voltage bases play no part.

Prints the worst |dV| and |d angle| (and where), and each DG's output; exits 0 when both are
within tolerance, 1 when not, 2 when the export cannot be read or OpenDSS does not solve it.
"""

import argparse
import json
import math
import os
import sys


def phase_a(dss, bus):
    """(|V| in volts line-to-neutral, angle in degrees) of phase 1 of `bus`, after checking
    that the three phases are balanced."""
    if dss.ActiveCircuit.SetActiveBus(bus) < 0:
        raise KeyError(bus)
    va = list(dss.ActiveCircuit.ActiveBus.VMagAngle)
    if len(va) < 6:
        raise ValueError(f"bus {bus}: {len(va) // 2} phases, expected 3")
    mags, angs = va[0::2][:3], va[1::2][:3]
    spread = max(mags) - min(mags)
    if spread > 1e-6 * max(mags):
        raise ValueError(f"bus {bus}: phases unbalanced ({mags})")
    return mags[0], angs[0]


def wrap(deg):
    return (deg + 180.0) % 360.0 - 180.0


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", help="the --out directory of `resync plant`")
    ap.add_argument("--tol-v-pct", type=float, default=0.5)
    ap.add_argument("--tol-angle-deg", type=float, default=0.5)
    a = ap.parse_args(argv)
    try:
        from dss import DSS
    except ImportError as e:
        print(f"opendss_check: dss-python is not installed ({e}): pip install dss-python")
        return 2
    d = os.path.abspath(a.dir)
    try:
        with open(os.path.join(d, "steady.json")) as f:
            steady = json.load(f)
        with open(os.path.join(d, "network.json")) as f:
            network = json.load(f)
    except (OSError, ValueError) as e:
        print(f"opendss_check: cannot read the export in {d}: {e}")
        return 2
    dss_path = os.path.join(d, "network.dss")
    if not os.path.exists(dss_path):
        print(f"opendss_check: no {dss_path}")
        return 2
    DSS.AllowForms = False
    cwd = os.getcwd()
    try:
        DSS.Text.Command = f'Redirect "{dss_path}"'
    except Exception as e:  # dss-python raises DSSException on a script error
        print(f"opendss_check: OpenDSS refused {dss_path}: {e}")
        return 2
    finally:
        os.chdir(cwd)
    sol = DSS.ActiveCircuit.Solution
    if not sol.Converged:
        print(f"opendss_check: OpenDSS did not converge ({sol.Iterations} iterations)")
        return 2
    print(
        f"opendss_check: {DSS.Version.splitlines()[0]}; solved `{network['scenario']}` at "
        f"{sol.Frequency} Hz in {sol.Iterations} iterations"
    )
    kv = {b["name"]: b["kv"] for b in network["buses"]}
    points = [(name, name, s) for name, s in steady["buses"].items()]
    for g in network["dgs"]:
        points.append((g["terminal"], f"{g['name']} terminal", steady["dgs"][g["name"]]))
        kv[g["terminal"]] = g["kv"]
    worst_v = (0.0, None)
    worst_a = (0.0, None)
    rows = []
    for bus, label, s in points:
        try:
            mag, ang = phase_a(DSS, bus.lower())
        except KeyError:
            print(f"opendss_check: bus {bus} is not in the OpenDSS circuit")
            return 2
        except ValueError as e:
            print(f"opendss_check: {e}")
            return 2
        v_pu = mag / (kv[bus] * 1000.0 / math.sqrt(3.0))
        dv = abs(v_pu - s["v_pu"]) * 100.0
        da = abs(wrap(ang - s["angle_deg"]))
        rows.append((label, s["v_pu"], v_pu, s["angle_deg"], ang, dv, da))
        if dv >= worst_v[0]:
            worst_v = (dv, label)
        if da >= worst_a[0]:
            worst_a = (da, label)
    print(f"{'bus':>16} {'model pu':>10} {'OpenDSS pu':>10} {'model deg':>10} {'OpenDSS deg':>11} {'|dV| %':>9} {'|da| deg':>9}")
    for label, vm, vd, am, ad, dv, da in rows:
        print(f"{label:>16} {vm:10.6f} {vd:10.6f} {am:10.4f} {ad:11.4f} {dv:9.5f} {da:9.5f}")
    # The DGs' outputs: DG1 is OpenDSS's source (its output is solved), the others are fixed.
    circuit = DSS.ActiveCircuit
    circuit.SetActiveElement("Vsource.source")
    p1 = -sum(circuit.ActiveCktElement.Powers[0:6:2])
    q1 = -sum(circuit.ActiveCktElement.Powers[1:6:2])
    g1 = network["dgs"][0]["name"]
    m1 = steady["dgs"][g1]
    print(
        f"opendss_check: {g1} (the source) delivers {p1:.3f} kW, {q1:.3f} kvar in OpenDSS; "
        f"the model {m1['p_w'] / 1e3:.3f} kW, {m1['q_var'] / 1e3:.3f} kvar"
    )
    ok = worst_v[0] <= a.tol_v_pct and worst_a[0] <= a.tol_angle_deg
    print(
        f"opendss_check: worst |dV| = {worst_v[0]:.5f} % ({worst_v[1]}), worst |dangle| = "
        f"{worst_a[0]:.5f} deg ({worst_a[1]}) over {len(rows)} buses; tolerance "
        f"{a.tol_v_pct} %, {a.tol_angle_deg} deg: {'pass' if ok else 'FAIL'}"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
