#!/usr/bin/env python3
"""The vision benchmark's peer: ArUco detection and marker poses with OpenCV from Python.

`vision bench` writes to this script's standard input one JSON line (the frames' size and
count, the dictionary, the detector settings, the image -> floor homography, the lens if
any, the markers' mount offset) and then the frames, 8-bit grey, row after row. Each frame is
read whole before its clock starts; the clock covers what `vision bench` times of its own:
detectMarkers, the lens undone on the corners (undistortPointsIter to convergence), and the
pose of each marker from its corners on the floor. The pose is written here from its
definition (centre of the four floor corners, the marker's x axis from the two edges that
run along it), independently of the Rust code.

Prints one JSON document: {"opencv": version, "times_ms": [...], "poses": [[frame, id, x,
y, theta], ...]}.
"""
import json
import sys
import time

import cv2
import numpy as np

DICTS = {
    "DICT_4X4_50": cv2.aruco.DICT_4X4_50,
    "DICT_4X4_100": cv2.aruco.DICT_4X4_100,
    "DICT_5X5_50": cv2.aruco.DICT_5X5_50,
    "DICT_6X6_50": cv2.aruco.DICT_6X6_50,
}


def detector_parameters(settings):
    p = cv2.aruco.DetectorParameters_create()
    if settings == "ours":
        p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_CONTOUR
        p.adaptiveThreshConstant = 10.0
        p.adaptiveThreshWinSizeMin = 13
        p.adaptiveThreshWinSizeMax = 13
        p.adaptiveThreshWinSizeStep = 10
    return p


def poses(corners, ids, h, lens, offset):
    """(id, x, y, theta) of each detected marker."""
    out = []
    for c, i in zip(corners, ids.flatten() if ids is not None else []):
        pts = c.reshape(-1, 1, 2).astype(np.float32)
        if lens is not None:
            k, d = lens
            crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 50, 1e-10)
            pts = cv2.undistortPointsIter(pts, k, d, None, k, crit)
        f = cv2.perspectiveTransform(pts.astype(np.float64), h).reshape(4, 2)
        centre = f.mean(axis=0)
        along = (f[1] + f[2]) - (f[0] + f[3])   # the marker's x axis
        across = (f[0] + f[1]) - (f[3] + f[2])  # its y axis
        x_axis = along + np.array([across[1], -across[0]])
        theta = float(np.arctan2(x_axis[1], x_axis[0]))
        s, co = np.sin(theta), np.cos(theta)
        ox, oy = offset
        x = centre[0] - (co * ox - s * oy)
        y = centre[1] - (s * ox + co * oy)
        out.append((int(i), float(x), float(y), theta))
    return out


def main():
    head = json.loads(sys.stdin.buffer.readline())
    w, hgt, n = head["width"], head["height"], head["frames"]
    dictionary = cv2.aruco.getPredefinedDictionary(DICTS[head["dictionary"]])
    params = detector_parameters(head["settings"])
    h = np.array(head["image_to_floor"], dtype=np.float64)
    lens = head.get("lens")
    if lens is not None:
        lens = (np.array(lens["camera_matrix"], dtype=np.float64),
                np.array(lens["distortion"], dtype=np.float64))
    offset = head["offset"]
    times, found = [], []
    for k in range(n):
        raw = sys.stdin.buffer.read(w * hgt)
        if len(raw) != w * hgt:
            sys.exit(f"frame {k}: {len(raw)} bytes of {w * hgt}")
        img = np.frombuffer(raw, dtype=np.uint8).reshape(hgt, w)
        t0 = time.perf_counter()
        corners, ids, _ = cv2.aruco.detectMarkers(img, dictionary, parameters=params)
        ps = poses(corners, ids, h, lens, offset)
        times.append((time.perf_counter() - t0) * 1e3)
        found.extend([k, *p] for p in ps)
    json.dump({"opencv": cv2.__version__, "times_ms": times, "poses": found}, sys.stdout)


if __name__ == "__main__":
    main()
