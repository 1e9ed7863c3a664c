#!/usr/bin/env bash
# The check with the real lerobot package (README, "Datasets", "LeRobot interchange"), in a scratch
# environment beside ours: lerobot and torch are not dependencies of vital_jax.
#   python3.12 -m venv /tmp/lrvenv && /tmp/lrvenv/bin/pip install "lerobot[dataset]==0.6.1"
#   apt-get install libavcodec-dev libavformat-dev libavutil-dev libswscale-dev ...   (torchcodec's FFmpeg)
# Run from the repository root: bash docs/results/lerobot_check/run.sh > docs/results/lerobot_check/output.txt
set -euo pipefail
HERE=docs/results/lerobot_check
W=${W:-/tmp/lr_check}
LR=/tmp/lrvenv/bin/python
export HF_HUB_OFFLINE=1 PYTHONPATH=$PWD
rm -rf "$W" && mkdir -p "$W"
# Ours -> LeRobot: three usb expert demonstrations (30 Hz, 64 px), and the same subsampled to 6 Hz.
.venv/bin/python experiments/collect.py --task usb --episodes 3 --worlds 3 --out "$W/usb30" 2>&1 | grep "expert success"
.venv/bin/python experiments/subsample.py --data "$W/usb30" --hz 6 --out "$W/usb6" 2>&1 | grep wrote
for d in usb6 usb30; do
  .venv/bin/python experiments/lerobot_export.py "$W/$d" --out "$W/lerobot_$d" 2>&1 | grep wrote
  $LR $HERE/load_export.py "$W/lerobot_$d" "$W/$d" torchcodec,pyav 2>&1 | grep -v "^ item [1-9]"
done
# LeRobot -> ours: a recording written by lerobot's own LeRobotDataset.create / add_frame / save_episode
# (its default encoder: AV1, yuv420p, crf 30), a force feature for the skin, imported with the flags.
$LR $HERE/record_foreign.py "$W/foreign" 2>&1 | grep recorded
.venv/bin/python experiments/lerobot_import.py "$W/foreign" --out "$W/foreign_ours" --tactile-key observation.force \
  --action-convention vital --mask all 2>&1 | grep wrote
$LR $HERE/compare_decoders.py "$W/foreign" "$W/foreign_ours" 2>&1 | tail -2
