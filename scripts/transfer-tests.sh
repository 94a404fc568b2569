#!/usr/bin/env bash
# Zero-shot tests of a model on every test map: the policy, its advisor alone and chance, with 2 and 8
# robots, the paper's protocol with the known map (docs/results/transfer-general/report.md).
# Usage: scripts/transfer-tests.sh MODEL_DIR OUT_DIR   (after cargo build --release; ~80 s)
set -u
model=$1; out=$2; mkdir -p "$out"
B=./target/release/host-trainer
maps="maps/env1.toml maps/env2.toml maps/corridor_swap.toml maps/crossing.toml maps/ros/turtlebot3_world.toml maps/ros/small_house.toml maps/ros/small_warehouse.toml maps/ros/depot.toml"
for m in $maps; do
  n=$(basename $m .toml)
  for a in 2 8; do
    ss=""
    if [ $a -eq 8 ] && grep -q crowd8 $m; then ss="--start-set crowd8"; fi
    if [ $a -eq 2 ] && grep -q '"real"' $m; then ss="--start-set real"; fi
    if [ $a -eq 2 ] && grep -q '"training"' $m; then ss="--start-set training"; fi
    for d in policy advice random; do
      f="$out/$n-$a-$d.json"
      [ -s "$f" ] && continue
      $B eval --checkpoint "$model" --map $m $ss --runs 5 --minutes 5 --agents $a --driver $d --prior-map on --json > "$f.tmp" 2> "$out/$n-$a-$d.err" && mv "$f.tmp" "$f"
      python3 -c "import json,sys; r=json.load(open('$f')); print('$n',$a,'$d', r.get('median_team_success'), r.get('collisions'), r.get('collision_sources'))" 2>/dev/null || echo "$n $a $d FAILED: $(tail -1 $out/$n-$a-$d.err)"
    done
  done
done
