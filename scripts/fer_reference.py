#!/usr/bin/env python3
"""Reference probabilities of the Python `fer` package (FER-2013 mini-Xception, the Keras `.hdf5`), for
the Rust judge's test (`instruments/tests/judge_matches_fer.rs`).

For each photograph: fer's own face finder (its Haar cascade), fer's own crop (square box, 10 px offsets,
40 px mean-grey border, cv2.resize to 64x64, [-1, 1]), and fer's own classifier call, unrounded. The
rounded `detect_emotions` output is checked against it. Needs a venv with `fer` (no deps), `tensorflow-cpu`,
`opencv-python-headless<5` (5.x dropped CascadeClassifier from cv2) and `h5py`:

    python3 -m venv /tmp/tfvenv && /tmp/tfvenv/bin/pip install tensorflow-cpu "opencv-python-headless<5" h5py
    /tmp/tfvenv/bin/pip install --no-deps fer==25.10.3
    /tmp/tfvenv/bin/python scripts/fer_reference.py OUT.json PHOTO...
"""
import json
import os
import sys

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")
import cv2  # noqa: E402
import numpy as np  # noqa: E402
from fer import __version__ as fer_version  # noqa: E402
from fer.fer import FER, PADDING  # noqa: E402


def main():
    out_path, photos = sys.argv[1], sys.argv[2:]
    fer = FER(use_tflite=False)
    labels = [FER._get_labels()[i] for i in range(7)]
    faces = []
    for photo in photos:
        img = cv2.imread(photo)
        gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        boxes = fer.find_faces(img, bgr=True, gray_img=gray)
        padded = FER.pad(gray)
        rounded = fer.detect_emotions(img, boxes)
        for box, r in zip(boxes, rounded):
            x, y, w, h = FER.tosquare(tuple(int(v) for v in box))
            x1, x2, y1, y2 = x - 10, x + w + 10, y - 10, y + h + 10
            x1, y1, x2, y2 = max(0, x1 + PADDING), max(0, y1 + PADDING), x2 + PADDING, y2 + PADDING
            crop = cv2.resize(padded[y1:y2, x1:x2], (64, 64))
            net_in = (crop.astype("float32") / 255.0 - 0.5) * 2.0
            p = np.array(fer._classify_emotions(net_in[None]))[0].astype(float)
            for k, lab in enumerate(labels):
                assert abs(round(p[k], 2) - r["emotions"][lab]) < 0.011, (photo, lab, p[k], r["emotions"][lab])
            faces.append({
                "photo": os.path.basename(photo),
                "box_xywh": [int(v) for v in box],
                "crop64": crop.flatten().tolist(),
                "probabilities": [round(float(v), 7) for v in p],
            })
            print(os.path.basename(photo), [int(v) for v in box], labels[int(np.argmax(p))], np.round(p, 3), file=sys.stderr)
    with open(out_path, "w") as f:
        json.dump({"fer_version": fer_version, "model": "fer/data/emotion_model.hdf5", "labels": labels,
                   "faces": faces}, f)
        f.write("\n")


if __name__ == "__main__":
    main()
