"""Records a small dataset with the real lerobot 0.6.1 writer (its own encoder, parquet and metadata) so that
vital_jax's importer can be checked on files LeRobot itself wrote."""
import sys
from pathlib import Path
import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

root = Path(sys.argv[1])
rng = np.random.default_rng(0)
features = {
    "observation.images.wrist": {"dtype": "video", "shape": (48, 64, 3), "names": ["height", "width", "channels"]},
    "observation.force": {"dtype": "float32", "shape": (6,), "names": ["fx", "fy", "fz", "tx", "ty", "tz"]},
    "observation.state": {"dtype": "float32", "shape": (6,), "names": None},
    "action": {"dtype": "float32", "shape": (5,), "names": ["dx", "dy", "dz", "dyaw", "gripper"]},
}
ds = LeRobotDataset.create("local/foreign", fps=10, features=features, root=root, robot_type="xarm")
truth = []
for episode, length in enumerate((9, 14)):
    frames = []
    for t in range(length):
        # smooth images (a moving gradient) so a lossy codec's error means something
        y, x = np.mgrid[:48, :64]
        image = np.stack([(x * 4 + t * 7) % 256, (y * 5 + episode * 40) % 256, np.full_like(x, 128)], -1).astype(np.uint8)
        frame = {"observation.images.wrist": image,
                 "observation.force": rng.normal(size=6).astype(np.float32) + 3.0,
                 "observation.state": rng.normal(size=6).astype(np.float32),
                 "action": np.concatenate([rng.uniform(-0.01, 0.01, 3), rng.uniform(-0.1, 0.1, 1), [t % 2]]).astype(np.float32),
                 "task": "insert the usb plug"}
        ds.add_frame(frame)
        frames.append({k: v for k, v in frame.items() if k != "task"})
    ds.save_episode()
    truth.append({k: np.stack([f[k] for f in frames]) for k in frames[0]})
ds.finalize()
np.savez(root.parent / "foreign_truth.npz", **{f"{i}/{k}": v for i, e in enumerate(truth) for k, v in e.items()})
print("recorded", ds.num_episodes, "episodes", ds.num_frames, "frames at", root)

