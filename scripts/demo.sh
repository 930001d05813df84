#!/usr/bin/env bash
# The main job of README.md. The multi-robot demo on the embedded simulator (issue 7) does not
# exist yet; until it does, this runs the most complete thing there is: the simulator recording a
# scripted run, then real Zenoh sessions between separate processes on loopback, exchanging
# probes and watching liveliness.
set -euo pipefail
cd "$(dirname "$0")/.."

scripts/install-deps.sh
cargo build --locked -p swarm-tests --bins
cargo build --locked -p swarm-sim --bin swarm-sim --bin swarm-eval
cargo build --locked -p swarm-agent --bin swarm-agent
cargo build --locked -p overhead-cam --bin overhead-cam

echo
echo "== The swarm demo (agents, coordination, formation) is not built yet."
echo "== Running what exists: the simulator, the localizer, the overhead camera, the wire protocol and the Zenoh bus."
echo
out="runs/demo-$(date +%Y%m%d-%H%M%S)"
echo "-- 1. The simulator: three robots drive figure eights in seed 003's arena for 20 s, recorded to $out:"
target/debug/swarm-sim record --seconds 20 --trajectory figure-eight --out "$out" --seed 1
ls -l "$out"
echo
echo "-- 1b. The agent's localizer (AX-12W wheel odometry + LiDAR odometry in the EKF, no camera) over that run:"
target/debug/swarm-eval odometry --run "$out"
echo "   and fused with a simulated overhead camera (2 mm, 0.2 deg, 30 Hz, 80 ms late, 2 % lost):"
target/debug/swarm-eval odometry --run "$out" --ground-truth
echo
echo "-- 1c. The overhead camera on rendered frames: calibrated from rendered ChArUco views, registered"
echo "   from floor anchors, then 20 frames of four robots at random poses (8 cm markers 10 cm up):"
target/debug/overhead-cam eval --frames 20 --family tag36h11
target/debug/overhead-cam eval --frames 20 --family aruco:DICT_6X6_250
echo
echo "-- 1d. Live: swarm-sim serve, overhead-cam rendering the simulator's poses at 30 frames/s, and"
echo "   swarm-agent for robot 1 with no start pose (it starts from its first ground truth), 20 s:"
sim_ep="tcp/127.0.0.1:$(( 20000 + RANDOM % 20000 ))"
cam_ep="tcp/127.0.0.1:$(( 20000 + RANDOM % 20000 ))"
target/debug/overhead-cam run --config config/overhead-cam.example.toml --source sim --swarm demo \
    --listen "$cam_ep" --connect "$sim_ep" > "$out/overhead-cam.jsonl" &
cam=$!
target/debug/swarm-agent --id 1 --hardware sim --swarm demo --connect "$cam_ep" --connect "$sim_ep" \
    > "$out/agent-1.jsonl" &
agent=$!
trap 'kill $cam $agent 2>/dev/null || true' EXIT
sleep 2
target/debug/swarm-sim serve --swarm demo --drive figure-eight --max-speed-m-s 0.3 --drive-after-s 2 \
    --duration-s 20 --listen "$sim_ep" > /dev/null
kill -TERM $cam $agent
wait $cam $agent || true
echo "   overhead-cam: $(tail -n 1 "$out/overhead-cam.jsonl")"
echo "   swarm-agent:  $(tail -n 1 "$out/agent-1.jsonl")"
echo
echo "-- 2. 20,000 probes from one process (as robots 1 and 2) to another, congestion control Block:"
endpoint="tcp/127.0.0.1:$(( 20000 + RANDOM % 20000 ))"
target/debug/bus-peer --swarm demo sink --listen "$endpoint" --expect 20000 --timeout-s 60 &
sink=$!
trap 'kill $sink $cam $agent 2>/dev/null || true' EXIT
sleep 1
target/debug/bus-peer --swarm demo source --connect "$endpoint" --count 20000 --robots 2 --timeout-s 60 >/dev/null
wait $sink
echo
echo "-- 3. Probe round trip (ping process <-> pong process), 5,000 round trips:"
target/debug/probe-latency --count 5000 --warmup 500
echo
echo "-- 4. A peer killed with SIGKILL, and one frozen with SIGSTOP (lease 1 s), seen gone:"
target/debug/bus-peer liveliness-detect --signal kill
target/debug/bus-peer liveliness-detect --signal stop --lease-ms 1000
echo
echo "Done. See docs/PERFORMANCE.md for the measured figures and docs/protocol.md for the messages."
