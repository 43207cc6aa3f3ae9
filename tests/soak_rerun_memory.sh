#!/usr/bin/env bash
# The live server over time (docs/server.md, "Memory, recordings, the viewer" and "Reliability
# figures"): two `felis serve` at rate 1 side by side. A has clients: the Rerun CLI saving
# its gRPC stream to /dev/null, two SSE clients on /api/stream, and a writer changing Psi
# and pushing the pelvis lightly once a second (so its session log grows). B has none.
# Both keep a 16 MB stream history (--rerun-memory-mb; default 256), full within a few
# minutes, so that what grows after it is a leak. A sample every 30 s (SAMPLE_S) to stdout;
# at the end each server's pacing over the whole run and the verdict, exit status 1 unless
# B's mean resident memory over the last quarter of the run exceeds its mean over the
# second quarter by less than 2 MB (flat), A's by less than 8 MB (its session log grows by
# design, up to 100,000 inputs, about 10 MB), and each kept real time within 1 %.
# CI runs a shortened version at rate max (tests/reliability.rs, memory_and_speed_stay_...).
#   bash tests/soak_rerun_memory.sh [SECONDS] [FELIS] [PORT_BASE]
#   (defaults 3600, target/release/felis, 18100: HTTP on BASE+1 and BASE+2, Rerun +1001, +1002)
set -euo pipefail
duration=${1:-3600}
felis=${2:-target/release/felis}
base=${3:-18100}
ha=$((base + 1)) hb=$((base + 2)) ra=$((base + 1001)) rb=$((base + 1002)) rv=$((base + 1099))
export PATH="$(python3 -c 'import sysconfig; print(sysconfig.get_path("scripts"))'):$PATH"
"$felis" serve --bind 127.0.0.1:$ha --rerun-port $ra --viewer-port 0 --rerun-memory-mb 16 >/dev/null 2>&1 &
a=$!
"$felis" serve --bind 127.0.0.1:$hb --rerun-port $rb --viewer-port 0 --rerun-memory-mb 16 >/dev/null 2>&1 &
b=$!
sleep 3
rerun --connect rerun+http://127.0.0.1:$ra/proxy --save /dev/null --port $rv >/dev/null 2>&1 &
curl -sN 127.0.0.1:$ha/api/stream >/dev/null 2>&1 &
curl -sN 127.0.0.1:$ha/api/stream >/dev/null 2>&1 &
(
  i=0
  while true; do
    psi=$([ $((i % 2)) = 0 ] && echo 0.27 || echo 0.23)
    curl -s -m 5 -H 'Content-Type: application/json' -X PUT 127.0.0.1:$ha/api/psi -d "{\"psi\": $psi, \"ramp_s\": 0.5}" >/dev/null || true
    curl -s -m 5 -H 'Content-Type: application/json' -X POST 127.0.0.1:$ha/api/perturb -d '{"body": "pelvis", "impulse": [0.02, 0]}' >/dev/null || true
    i=$((i + 1))
    sleep 1
  done
) &
trap 'kill -- -$$ 2>/dev/null || kill $a $b' EXIT
simt() { curl -s -m 5 "127.0.0.1:$1/api/state" | python3 -c 'import json,sys; s=json.load(sys.stdin); print(s["t"], s["fallen"])'; }
start=$(date +%s.%N)
read -r a0 _ <<<"$(simt $ha)"
read -r b0 _ <<<"$(simt $hb)"
samples=$(mktemp)
echo "wall_s rss_a_kb rss_b_kb simt_a fallen_a simt_b fallen_b"
while true; do
  now=$(date +%s.%N)
  wall=$(python3 -c "print(round($now - $start, 3))")
  echo "$wall $(ps -o rss= -p $a) $(ps -o rss= -p $b) $(simt $ha) $(simt $hb)" | tee -a "$samples"
  python3 -c "import sys; sys.exit(0 if $wall < $duration else 1)" || break
  sleep "${SAMPLE_S:-30}"
done
read -r a1 _ <<<"$(simt $ha)"
read -r b1 _ <<<"$(simt $hb)"
end=$(date +%s.%N)
python3 - "$samples" <<EOF
import sys
w = $end - $start
pa, pb = 100 * (($a1 - $a0) / w - 1), 100 * (($b1 - $b0) / w - 1)
print(f'pacing over {w:.1f} s: A {pa:+.4f} %, B {pb:+.4f} %')
rows = [l.split() for l in open(sys.argv[1])]
def mean(col, lo, hi):
    v = [float(r[col]) for r in rows if lo * $duration <= float(r[0]) < hi * $duration + 1]
    return sum(v) / max(len(v), 1)
bad = []
for name, col, pace, bound in [('A', 1, pa, 8192), ('B', 2, pb, 2048)]:
    grew = mean(col, 0.75, 1.0) - mean(col, 0.25, 0.5)
    print(f'{name}: mean resident memory, last quarter minus second quarter: {grew:+.0f} kB')
    if grew >= bound:
        bad.append(f'{name} memory grew {grew:.0f} kB')
    if abs(pace) >= 1:
        bad.append(f'{name} off real time by {pace:+.2f} %')
print('verdict: ' + ('; '.join(bad) if bad else 'flat memory, real time'))
sys.exit(1 if bad else 0)
EOF
