"""Felis from Python: drive a live server over its REST API and event stream, run a
headless sweep, and load a run's trace and step tables with pandas into a plot.

    python3 docs/examples/felis_from_python.py [--felis target/release/felis] [--out DIR]

Needs pandas, pyarrow and matplotlib (pip); the REST and stream parts use only the
standard library. CI runs it (tests/e2e.rs, `the_python_example_runs`).
"""

import argparse
import json
import pathlib
import subprocess
import threading
import time
import urllib.request


def call(base, method, path, body=None):
    """One JSON request; the answer as a dict (errors raise, with the server's message)."""
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(base + path, data=data, method=method,
                                 headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=10) as r:
        return json.load(r)


def events(base, into, stop):
    """Collect the stream's `event` messages (touch-downs, lift-offs, phases, pushes)."""
    with urllib.request.urlopen(base + "/api/stream", timeout=10) as r:
        kind = None
        for raw in r:
            line = raw.decode().rstrip("\n")
            if line.startswith("event: "):
                kind = line[7:]
            elif line.startswith("data: ") and kind == "event":
                into.append(json.loads(line[6:]))
            if stop.is_set():
                return


def live(felis, out):
    """Start `felis serve`, walk faster, push, and save the session for replay."""
    srv = subprocess.Popen([felis, "serve", "--bind", "127.0.0.1:0", "--rerun-port", "0",
                            "--rate", "4"], stdout=subprocess.PIPE, text=True)
    try:
        base = srv.stdout.readline().strip().removeprefix("felis: listening on ")
        seen, stop = [], threading.Event()
        threading.Thread(target=events, args=(base, seen, stop), daemon=True).start()
        while call(base, "GET", "/api/state")["t"] < 3.0:
            time.sleep(0.1)
        step = call(base, "PUT", "/api/psi", {"psi": 0.35, "ramp_s": 1.0})["applied_at_step"]
        call(base, "POST", "/api/perturb", {"body": "pelvis", "impulse": [0.2, 0.0]})
        while call(base, "GET", "/api/state")["t"] < 8.0:
            time.sleep(0.1)
        call(base, "POST", "/api/pause")
        metrics = call(base, "GET", "/api/metrics")
        (out / "session.json").write_text(json.dumps(call(base, "GET", "/api/session")))
        stop.set()
        touch_downs = sum(e["kind"] == "touch_down" for e in seen)
        print(f"live: Psi 0.35 from step {step}; {touch_downs} touch-downs streamed; "
              f"speed {metrics['speed_m_s']:.3f} m/s; session saved")
        return metrics, touch_downs
    finally:
        srv.terminate()
        srv.wait(timeout=10)


def sweep(felis):
    """A headless sweep over Psi: one JSON report per run."""
    out = subprocess.run([felis, "sweep", "--psi", "0.1:0.4:0.15", "--duration", "10",
                          "--warmup", "3", "--json"], check=True, capture_output=True, text=True)
    runs = json.loads(out.stdout)
    for r in runs:
        print(f"sweep: Psi {r['psi']:.2f}: {r['speed_m_s']:.3f} m/s, lag {r['phase_lag']:.2f}")
    return runs


def tables(felis, out):
    """One run's trace and steps as Parquet, into pandas, into a plot."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd
    import pyarrow.parquet as pq

    trace, steps = out / "walk.parquet", out / "steps.parquet"
    subprocess.run([felis, "run", "--psi", "0.3", "--duration", "10", "--warmup", "3",
                    "--trace", str(trace), "--trace-hz", "200", "--steps", str(steps)],
                   check=True, capture_output=True)
    t = pd.read_parquet(trace)
    s = pd.read_parquet(steps)
    units = {f.name: f.metadata[b"unit"].decode() for f in pq.read_schema(trace)}
    fig, (a, b) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for leg in ["left", "right"]:
        a.plot(t["t"], t[f"{leg}/joints/angle/knee"], label=f"{leg} knee")
        b.plot(t["t"], t[f"{leg}/ground_force/normal"], label=f"{leg} toe")
    a.set_ylabel(f"knee angle ({units['left/joints/angle/knee']})")
    b.set_ylabel(f"normal force ({units['left/ground_force/normal']})")
    b.set_xlabel(f"time ({units['t']})")
    a.legend()
    b.legend()
    fig.savefig(out / "walk.png", dpi=80)
    per_leg = s[s["t_start"] >= 3.0].groupby("leg")[["stance", "swing", "duty"]].mean()
    print(f"tables: {len(t)} trace rows, {len(s)} steps\n{per_leg.round(3)}")
    return t, s


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--felis", default="target/release/felis")
    p.add_argument("--out", default="target/python-example")
    a = p.parse_args()
    out = pathlib.Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    live(a.felis, out)
    sweep(a.felis)
    tables(a.felis, out)
    print(f"wrote {out}/session.json, walk.parquet, steps.parquet, walk.png")


if __name__ == "__main__":
    main()
