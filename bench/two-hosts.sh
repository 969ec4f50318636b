#!/usr/bin/env bash
# Figures of a system across two hosts, on one machine: two network namespaces joined by a
# veth pair (as tests/hosts.rs does), each with its own /dev/shm and iceoryx2 folder, so the
# only way between them is the gateways' Zenoh link. Needs root and the release binaries
# (`cargo build --release --workspace`). Prints, each against one host in the same run:
#   1. pose -> all commands held, p50 / p99 (`supervisor bench`, 4 agents, real time, 30 Hz),
#      with robots 3 and 4 on host b;
#   2. the bytes per sample that cross, each way (host b's gateway's counts);
#   3. lockstep throughput, agents x samples per second, with the upper half of the robots on
#      host b, for n = 4, 16, 64.
# Usage: bench/two-hosts.sh [SAMPLES]   (real-time samples, default 900)
set -euo pipefail
BIN=${BIN:-$(cd "$(dirname "$0")/.." && pwd)/target/release}
SAMPLES=${1:-900}
TAG=$$
NA=fmbench${TAG}a NB=fmbench${TAG}b VA=vb${TAG}a VB=vb${TAG}b
A=10.79.0.1 BADDR=10.79.0.2
WORK=$(mktemp -d)
cleanup() {
  ip netns pids "$NB" 2>/dev/null | xargs -r kill 2>/dev/null || true
  ip netns del "$NA" 2>/dev/null || true
  ip netns del "$NB" 2>/dev/null || true
  rm -rf "$WORK"
}
trap cleanup EXIT
ip netns add "$NA"; ip netns add "$NB"
ip link add "$VA" type veth peer name "$VB"
ip link set "$VA" netns "$NA"; ip link set "$VB" netns "$NB"
ip -n "$NA" addr add $A/24 dev "$VA"; ip -n "$NB" addr add $BADDR/24 dev "$VB"
for n in "$NA" "$NB"; do ip -n "$n" link set lo up; done
ip -n "$NA" link set "$VA" up; ip -n "$NB" link set "$VB" up
PRIVATE='mount -t tmpfs tmpfs /dev/shm &&'  # the host's shared memory and iceoryx2's folders
on() { local ns=$1; shift; ip netns exec "$ns" unshare --mount --propagation private sh -c "$PRIVATE $*"; }

# hosts.toml for n robots, the upper half on host b; prints that half
hosts_file() {
  local n=$1 lo=$(( $1 / 2 + 1 ))
  printf 'host = "a"\nlisten = "tcp/%s:7447"\n[[remote]]\nname = "b"\nrobots = [%s]\n' \
    $A "$(seq -s, $lo "$n")" > "$WORK/hosts-$n.toml"
  seq $lo "$n"
}

# host b: its gateway, then (once it is up) the agents of the given robots, in the background
start_b() {
  local d=$1; shift
  local agents="" up=/dev/shm/fm_${d}_remote_nodes
  for k in "$@"; do agents="$agents $BIN/agent --domain $d --id $k & "; done
  setsid ip netns exec "$NB" unshare --mount --propagation private sh -c \
    "$PRIVATE ($BIN/gateway --domain $d --host b --connect tcp/$A:7447 2> $WORK/gateway-$d.log &) ;
     until [ -e $up ]; do sleep 0.02; done; $agents wait; pkill -TERM -x gateway; sleep 0.3" \
    > /dev/null 2>&1 &
  echo $!
}

json() { python3 -c "import json,sys; d=json.load(sys.stdin); print($1)"; }

echo "== real time, 4 agents, $SAMPLES samples at 30 Hz: pose -> all commands held (us)"
one=$(on "$NA" "$BIN/supervisor bench --agents 4 --samples $SAMPLES --json 2>/dev/null")
hosts_file 4 > /dev/null
bpid=$(start_b bt 3 4)
two=$(on "$NA" "$BIN/supervisor bench --agents 4 --samples $SAMPLES --domain bt --hosts $WORK/hosts-4.toml --json 2>/dev/null")
wait "$bpid" 2>/dev/null || true
q() { echo "$1" | json "d['iceoryx2_us']['$2']"; }
o50=$(q "$one" p50) o99=$(q "$one" p99) t50=$(q "$two" p50) t99=$(q "$two" p99)
echo "  one host                 p50 / p99  $o50 / $o99"
echo "  two hosts (3, 4 on b)    p50 / p99  $t50 / $t99"
python3 -c "print('  ratio two/one            p50 %.2fx, p99 %.2fx' % ($t50/$o50, $t99/$o99))"
sleep 1
counts=$(grep -o 'out_bytes: [0-9]*, in_messages: [0-9]*, in_bytes: [0-9]*' "$WORK/gateway-bt.log" | tail -1)
out=$(echo "$counts" | sed 's/out_bytes: \([0-9]*\).*/\1/'); in=$(echo "$counts" | sed 's/.*in_bytes: \([0-9]*\)/\1/')
echo "  bytes per sample crossing: a -> b $(( in / SAMPLES )), b -> a $(( out / SAMPLES )) (everything: frames, states, commands, status, plan)"

echo "== lockstep, set1, 600 samples: agents x samples per second (the upper half of the robots on host b)"
for n in 4 16 64; do
  r1=$(on "$NA" "cd $WORK && $BIN/supervisor run -e set1 --agents $n --duration 20 --domain l$n --out one-$n --json 2>/dev/null")
  robots=$(hosts_file "$n")
  bpid=$(start_b h$n $robots)
  r2=$(on "$NA" "cd $WORK && $BIN/supervisor run -e set1 --agents $n --duration 20 --domain h$n --out two-$n --hosts $WORK/hosts-$n.toml --json 2>/dev/null")
  wait "$bpid" 2>/dev/null || true
  t1=$(echo "$r1" | json "'%.0f' % (d['agents'] * d['samples'] / d['wall_s'])")
  t2=$(echo "$r2" | json "'%.0f' % (d['agents'] * d['samples'] / d['wall_s'])")
  same=$(cmp -s "$WORK/one-$n/samples.csv" "$WORK/two-$n/samples.csv" && echo "samples.csv identical" || echo "samples.csv DIFFER")
  echo "  n = $n: one host $t1, two hosts $t2 ($(python3 -c "print('%.2f' % ($t2/$t1))")x; $same)"
done
