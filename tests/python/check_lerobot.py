"""Opens a facetwin LeRobot export with the real `lerobot` reader and checks it against the values
facetwin read from the MCAP shards.

Usage: python check_lerobot.py EXPORT_DIR EXPECTED_JSON

EXPECTED_JSON (written by tests/lerobot.rs from the MCAP shards): {"frames": N, "episodes": E,
"fps": F, "width": W, "height": H, "samples": [{"frame": i, "sample_index": s, "action": [...32],
"state": [...32], "landmarks_px": [[x, y], ...70], "visible": [...70], "status": k,
"image_rgb_sum": int}, ...]}. Prints one line per check and "N passed, 0 failed" at the end; exits 1 on
the first mismatch.
"""
import io
import json
import sys

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata

root, expected_path = sys.argv[1], sys.argv[2]
expected = json.load(open(expected_path))
passed = 0


def check(ok, what):
    global passed
    if not ok:
        print(f"FAILED: {what}")
        sys.exit(1)
    passed += 1
    print(f"ok: {what}")


meta = LeRobotDatasetMetadata("facetwin/test", root=root)
check(meta.info["codebase_version"] == "v3.0", "codebase_version v3.0")
check(meta.total_frames == expected["frames"], f"total_frames {meta.total_frames}")
check(meta.total_episodes == expected["episodes"], f"total_episodes {meta.total_episodes}")
check(abs(meta.fps - expected["fps"]) < 1e-9, f"fps {meta.fps}")
check(meta.camera_keys == ["observation.images.face"], f"camera keys {meta.camera_keys}")
check(set(meta.stats) >= {"action", "observation.state", "observation.images.face"}, "stats for action, state, image")

ds = LeRobotDataset("facetwin/test", root=root)
check(len(ds) == expected["frames"], f"len(ds) = {len(ds)}")
for e in expected["samples"]:
    item = ds[e["frame"]]
    i = e["frame"]
    check(int(item["sample_index"]) == e["sample_index"], f"frame {i}: sample_index {e['sample_index']}")
    check(np.array_equal(item["action"].numpy(), np.asarray(e["action"], dtype=np.float32)), f"frame {i}: action equal")
    check(np.array_equal(item["observation.state"].numpy(), np.asarray(e["state"], dtype=np.float32)), f"frame {i}: observation.state equal")
    check(
        np.array_equal(item["observation.landmarks_px"].numpy(), np.asarray(e["landmarks_px"], dtype=np.float32)),
        f"frame {i}: landmarks_px equal",
    )
    check(
        item["observation.landmarks_visible"].numpy().astype(bool).tolist() == e["visible"],
        f"frame {i}: landmarks_visible equal",
    )
    check(int(item["observation.status"]) == e["status"], f"frame {i}: status {e['status']}")
    img = item["observation.images.face"]
    check(tuple(img.shape) == (3, expected["height"], expected["width"]), f"frame {i}: image shape {tuple(img.shape)}")
    rgb_sum = int((img.numpy().astype(np.float64) * 255.0).round().astype(np.int64).sum())
    check(rgb_sum == e["image_rgb_sum"], f"frame {i}: image pixels equal (sum {rgb_sum})")
    check(item["task"] == meta.tasks.index[0], f"frame {i}: task {item['task']!r}")
ep = meta.episodes[expected["episodes"] - 1]
check(ep["dataset_to_index"] == expected["frames"], "last episode ends at the last frame")
print(f"{passed} passed, 0 failed")
