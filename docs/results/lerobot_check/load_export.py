"""Loads an export of vital_jax with the real lerobot 0.6.1 (LeRobotDataset, local root) and compares every frame
with the source episodes: action, tactile and mask exactly, the wrist image within the codec error; then a
delta_timestamps window. Usage: load_export.py LRDIR OURDIR torchcodec,pyav"""
import json, sys
from pathlib import Path
import numpy as np
import lerobot
from lerobot.datasets.lerobot_dataset import LeRobotDataset

lrdir, src = Path(sys.argv[1]), Path(sys.argv[2])
meta = json.loads((src / "metadata.json").read_text())
episodes = [np.load(src / e["file"]) for e in meta["episodes"]]
print("lerobot", lerobot.__version__)
for backend in sys.argv[3].split(","):
    ds = LeRobotDataset("local/vital_export", root=lrdir, video_backend=backend, return_uint8=True)
    print(backend, "frames", len(ds), "episodes", ds.num_episodes, "fps", ds.fps, "camera_keys", ds.meta.camera_keys)
    print("tasks", ds.meta.tasks.to_dict())
    worst = 0
    for idx in range(len(ds)):
        item = ds[idx]
        e, t = int(item["episode_index"]), int(item["frame_index"])
        ref = episodes[e]
        img = item["observation.images.wrist"].numpy().transpose(1, 2, 0)
        worst = max(worst, int(np.abs(img.astype(int) - ref["wrist_rgb"][t].astype(int)).max()))
        assert np.array_equal(item["action"].numpy(), ref["actions"][t]), idx
        assert np.array_equal(item["observation.tactile"].numpy(), ref["tactile"][t]), idx
        mask = item["vital.wrist_seg"].numpy()
        assert mask.shape == ref["wrist_seg"][t].shape and np.array_equal(mask, ref["wrist_seg"][t]), idx
        if idx in (0, len(ds) - 1):
            print(" item", idx, {k: (tuple(v.shape), str(v.dtype)) if hasattr(v, "shape") else v for k, v in item.items()})
    print(backend, "all", len(ds), "frames: action, tactile and mask equal; wrist image max abs error", worst, "/ 255")
    delta = LeRobotDataset("local/vital_export", root=lrdir, video_backend=backend,
                           delta_timestamps={"observation.images.wrist": [-1 / ds.fps, 0.0], "action": [0.0, 1 / ds.fps]})
    item = delta[5]
    print(backend, "delta_timestamps item 5:", tuple(item["observation.images.wrist"].shape), tuple(item["action"].shape))
print("stats keys", sorted(ds.meta.stats))
