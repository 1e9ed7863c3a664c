"""Our import of a LeRobot-written recording against LeRobot's own decoding of it, frame by frame."""
import json, sys
from pathlib import Path
import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset
root, ours = Path(sys.argv[1]), Path(sys.argv[2])
meta = json.loads((ours / "metadata.json").read_text())
episodes = [np.load(ours / e["file"]) for e in meta["episodes"]]
for backend in ("torchcodec", "pyav"):
    ds = LeRobotDataset("local/foreign", root=root, video_backend=backend, return_uint8=True)
    worst, shifted = 0, []
    for idx in range(len(ds)):
        item = ds[idx]
        e, t = int(item["episode_index"]), int(item["frame_index"])
        image = item["observation.images.wrist"].numpy().transpose(1, 2, 0)[:, 8:56]  # the centre 48 x 48 crop
        ref = episodes[e]["wrist_rgb"]
        worst = max(worst, int(np.abs(image.astype(int) - ref[t].astype(int)).max()))
        if t + 1 < len(ref):
            shifted.append(np.abs(image.astype(int) - ref[t + 1].astype(int)).mean())
        assert np.array_equal(item["action"].numpy(), episodes[e]["actions"][t])
    print(f"{backend}: {len(ds)} frames; our import vs LeRobot's decoding: max abs difference {worst} / 255 "
          f"(against the next frame instead: mean {np.mean(shifted):.1f}); actions equal")
