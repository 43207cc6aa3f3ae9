#!/usr/bin/env bash
# Resident memory of the live Rerun stream over time (README, "Memory of the live stream"):
# two `felis serve` at rate 1 side by side, A with a client connected to its stream (the
# Rerun CLI saving it to /dev/null), B without; a sample every 30 s to stdout.
#   bash tests/soak_rerun_memory.sh [SECONDS] [FELIS]   (default 3600, target/release/felis)
set -euo pipefail
duration=${1:-3600}
felis=${2:-target/release/felis}
export PATH="$(python3 -c 'import sysconfig; print(sysconfig.get_path("scripts"))'):$PATH"
"$felis" serve --bind 127.0.0.1:18101 --rerun-port 19101 --viewer-port 0 >/dev/null 2>&1 &
a=$!
"$felis" serve --bind 127.0.0.1:18102 --rerun-port 19102 --viewer-port 0 >/dev/null 2>&1 &
b=$!
sleep 3
rerun --connect rerun+http://127.0.0.1:19101/proxy --save /dev/null --port 19199 >/dev/null 2>&1 &
c=$!
trap 'kill -- -$$ 2>/dev/null || kill $a $b $c' EXIT
simt() { curl -s -m 5 "127.0.0.1:$1/api/state" | python3 -c 'import json,sys; print(json.load(sys.stdin)["t"])'; }
start=$(date +%s)
echo "wall_s rss_a_kb rss_b_kb simt_a simt_b"
while [ $(($(date +%s) - start)) -lt "$duration" ]; do
  echo "$(($(date +%s) - start)) $(ps -o rss= -p $a) $(ps -o rss= -p $b) $(simt 18101) $(simt 18102)"
  sleep 30
done
