#!/usr/bin/env bash
# The main job of README.md. The one-command demo launcher (issue 7) does not exist yet; until it
# does, this runs the most complete thing there is: the simulator recording a scripted run and its
# evaluation, the overhead camera's evaluation, the swarm's task live over Zenoh (simulator,
# camera, three agents forming up around the target), then the bus measurements.
set -euo pipefail
cd "$(dirname "$0")/.."

scripts/install-deps.sh
cargo build --locked -p swarm-tests --bins
cargo build --locked -p swarm-sim --bin swarm-sim --bin swarm-eval
cargo build --locked -p swarm-agent --bin swarm-agent
cargo build --locked -p overhead-cam --bin overhead-cam

echo
echo "== The one-command demo launcher (swarm-sim demo, issue 7) is not built yet; this script runs the"
echo "== pieces: the simulator, the localizer, the overhead camera, the swarm task over Zenoh, the bus."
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
echo "-- 1d. Live, the swarm's task: swarm-sim serve (robots obeying wheel commands), overhead-cam rendering"
echo "   the simulator's poses at 30 frames/s, and three swarm-agents with no start pose: each starts from"
echo "   its first ground truth, detects the target cylinder with its LiDAR, the swarm elects a task master,"
echo "   the master plans the formation, and the robots drive into it around the target (25 s):"
sim_ep="tcp/127.0.0.1:$(( 20000 + RANDOM % 10000 ))"
cam_ep="tcp/127.0.0.1:$(( 30000 + RANDOM % 10000 ))"
target/debug/overhead-cam run --config config/overhead-cam.example.toml --source sim --swarm demo \
    --listen "$cam_ep" --connect "$sim_ep" > "$out/overhead-cam.jsonl" &
cam=$!
agents=()
agent_eps=()
for id in 1 2 3; do
  ep="tcp/127.0.0.1:$(( 40000 + id * 100 + RANDOM % 100 ))"
  connects=(--connect "$cam_ep" --connect "$sim_ep")
  for other in "${agent_eps[@]}"; do connects+=(--connect "$other"); done
  target/debug/swarm-agent --id "$id" --hardware sim --swarm demo --config config/agent-task.example.toml \
      --listen "$ep" "${connects[@]}" > "$out/agent-$id.jsonl" &
  agents+=($!)
  agent_eps+=("$ep")
done
trap 'kill $cam ${agents[*]} 2>/dev/null || true' EXIT
sleep 2
target/debug/swarm-sim serve --swarm demo --duration-s 25 --listen "$sim_ep" > /dev/null
kill -TERM $cam "${agents[@]}"
wait $cam "${agents[@]}" || true
echo "   overhead-cam: $(tail -n 1 "$out/overhead-cam.jsonl" | cut -c1-220)…"
for id in 1 2 3; do
  echo "   swarm-agent $id: $(tail -n 1 "$out/agent-$id.jsonl" | grep -o '"task":{[^}]*}')"
done
echo
echo "-- 2. 20,000 probes from one process (as robots 1 and 2) to another, congestion control Block:"
endpoint="tcp/127.0.0.1:$(( 20000 + RANDOM % 20000 ))"
target/debug/bus-peer --swarm demo sink --listen "$endpoint" --expect 20000 --timeout-s 60 &
sink=$!
trap 'kill $sink $cam ${agents[*]} 2>/dev/null || true' EXIT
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
