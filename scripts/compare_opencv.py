#!/usr/bin/env python3
"""Side by side: millpose's marker detector and pose against OpenCV's, on the same images in the same run.

Usage:
    pip install numpy opencv-contrib-python-headless
    cargo build --release
    python3 scripts/compare_opencv.py [--rounds N] [CASE_DIR ...]

CASE_DIR holds frame_*.png and truth.json (per image: every marker's exact corners_px, and for pose cases
camera_from_target) like ../shared/reference/marker_cases/* (the default) or `millpose render` output; with
camera.toml and target.toml the pose is compared too. Both run on one thread: OpenCV with
cv2.setNumThreads(1), millpose is single-threaded. OpenCV uses DICT_4X4_100 with CORNER_REFINE_SUBPIX and
solvePnP ITERATIVE over all corners of the detected target markers; millpose `detect --json` and
`pose --json`. Times are per frame (detection only, images already decoded), medians over the case.

On a shared or busy machine single timings swing by 2x: `--rounds N` (default 5) runs both systems N times,
alternating, and takes each image's fastest time of each system before the medians (the accuracy figures
are those of the first round; both systems give the same detections every round).
"""
import json, os, subprocess, sys, time, tomllib

import cv2
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
# The release binary where cargo puts it (CARGO_TARGET_DIR when set, as in CI), or $MILLPOSE.
MILLPOSE = os.environ.get("MILLPOSE") or os.path.join(
    os.environ.get("CARGO_TARGET_DIR") or os.path.join(HERE, "..", "target"), "release", "millpose"
)


def score(truth, found):
    """recall, false detections, corner errors (px), for {name: [(id, corners)]} against truth."""
    n_true = n_found = n_false = 0
    errors = []
    for name, t in truth.items():
        gt = {m["id"]: np.array(m["corners_px"]) for m in t["markers"]}
        n_true += len(gt)
        for marker_id, corners in found.get(name, []):
            if marker_id in gt:
                n_found += 1
                errors.append(np.linalg.norm(np.asarray(corners) - gt[marker_id], axis=1))
            else:
                n_false += 1
    e = np.concatenate(errors) if errors else np.array([np.nan])
    return n_found / max(n_true, 1), n_false, float(np.sqrt((e ** 2).mean())), float(np.percentile(e, 95))


def pose_error(truth, poses):
    t_err, r_err = [], []
    for name, t in truth.items():
        p = poses.get(name)
        if p is None or "camera_from_target" not in t:
            continue
        rt, tt = np.array(t["camera_from_target"]["rotation"]), np.array(t["camera_from_target"]["translation_mm"])
        rp, tp = p
        t_err.append(np.linalg.norm(tt - tp))
        r_err.append(np.degrees(np.arccos(np.clip((np.trace(rt.T @ rp) - 1) / 2, -1, 1))))
    return (float(np.mean(t_err)), float(np.mean(r_err)), len(t_err)) if t_err else None


def opencv_run(case, names, camera, target):
    cv2.setNumThreads(1)
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_100), params)
    found, poses, detect_secs, pose_secs = {}, {}, [], []
    for name in names:
        img = cv2.imread(os.path.join(case, name), cv2.IMREAD_GRAYSCALE)
        t0 = time.perf_counter()
        corners, ids, _ = detector.detectMarkers(img)
        detect_secs.append(time.perf_counter() - t0)
        ids = [] if ids is None else ids.flatten().tolist()
        found[name] = [(i, c.reshape(4, 2)) for i, c in zip(ids, corners)]
        if camera is not None:
            obj, imgp = [], []
            for i, c in zip(ids, corners):
                if i in target:
                    obj.extend(target[i])
                    imgp.extend(c.reshape(4, 2))
            if len(obj) >= 4:
                t0 = time.perf_counter()
                ok, rvec, tvec = cv2.solvePnP(np.array(obj, float), np.array(imgp, float), camera[0], camera[1],
                                              flags=cv2.SOLVEPNP_ITERATIVE)
                pose_secs.append(time.perf_counter() - t0)
                if ok:
                    poses[name] = (cv2.Rodrigues(rvec)[0], tvec.flatten())
    return found, poses, detect_secs, pose_secs


def millpose_run(case, names, has_pose):
    paths = [os.path.join(case, n) for n in names]
    if has_pose:
        cmd = [MILLPOSE, "pose", "--camera", os.path.join(case, "camera.toml"), "--target",
               os.path.join(case, "target.toml"), *paths, "--json"]
    else:
        cmd = [MILLPOSE, "detect", *paths, "--json"]
    doc = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)
    found, poses, detect_secs, pose_secs = {}, {}, [], []
    for image in doc["images"]:
        name = os.path.basename(image["path"])
        found[name] = [(m["id"], m["corners_px"]) for m in image["markers"]]
        detect_secs.append(image["detect_secs"])
        if image.get("camera_from_target"):
            p = image["camera_from_target"]
            poses[name] = (np.array(p["rotation"]), np.array(p["translation_mm"]))
            pose_secs.append(image["pose_secs"])
    return found, poses, detect_secs, pose_secs


def fastest(runs):
    """Per image, the least of the rounds' times (a list of equally long lists)."""
    return [min(times) for times in zip(*runs)]


def main():
    args = sys.argv[1:]
    rounds = 5
    if args[:1] == ["--rounds"]:
        rounds, args = max(1, int(args[1])), args[2:]
    cases = args or [os.path.join(HERE, "..", "..", "shared", "reference", "marker_cases", c)
                             for c in ("flat-sharp", "flat-blurred", "cube")]
    for case in cases:
        truth = {os.path.basename(i["path"]): i for i in json.load(open(os.path.join(case, "truth.json")))["images"]}
        names = sorted(truth)
        camera = target = None
        has_pose = os.path.exists(os.path.join(case, "camera.toml")) and os.path.exists(os.path.join(case, "target.toml"))
        if has_pose:
            c = tomllib.load(open(os.path.join(case, "camera.toml"), "rb"))
            k = np.array([[c["fx"], c.get("skew", 0.0), c["cx"]], [0, c["fy"], c["cy"]], [0, 0, 1]])
            camera = (k, np.array(c.get("distortion", [0.0] * 5), float))
            t = tomllib.load(open(os.path.join(case, "target.toml"), "rb"))
            target = {m["id"]: m["corners_mm"] for m in t["markers"]}
        # Alternate the two systems so that both see the same machine state.
        ocv_rounds, our_rounds = [], []
        for _ in range(rounds):
            ocv_rounds.append(opencv_run(case, names, camera, target))
            our_rounds.append(millpose_run(case, names, has_pose))
        ocv, ours = ocv_rounds[0], our_rounds[0]
        ocv = (ocv[0], ocv[1], fastest([r[2] for r in ocv_rounds]), fastest([r[3] for r in ocv_rounds]))
        ours = (ours[0], ours[1], fastest([r[2] for r in our_rounds]), fastest([r[3] for r in our_rounds]))
        print(f"== {os.path.basename(os.path.normpath(case))}: {len(names)} images, fastest of {rounds} rounds")
        rows = {}
        for label, (found, poses, detect_secs, pose_secs) in (("opencv", ocv), ("millpose", ours)):
            recall, false, rms, p95 = score(truth, found)
            line = (f"{label:9s} recall {recall:.3f} false {false} corner rms {rms:.3f} p95 {p95:.3f} px  "
                    f"detect median {np.median(detect_secs) * 1e3:.3f} ms")
            pe = pose_error(truth, poses) if has_pose else None
            if pe:
                line += f"  pose {pe[0]:.2f} mm {pe[1]:.3f} deg over {pe[2]}, median {np.median(pose_secs) * 1e6:.0f} us"
            print(line)
            rows[label] = (recall, rms, np.median(detect_secs), pe)
        o, m = rows["opencv"], rows["millpose"]
        ratio = f"recall {m[0] / o[0]:.3f}  corner rms {m[1] / o[1]:.3f}  time {m[2] / o[2]:.3f}"
        if o[3] and m[3]:
            ratio += f"  pose mm {m[3][0] / o[3][0]:.3f} deg {m[3][1] / o[3][1]:.3f}"
        print(f"millpose / opencv: {ratio}")


if __name__ == "__main__":
    main()
