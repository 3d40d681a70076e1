"""``soarguide detect`` end to end, through the real entry point."""

import json
import subprocess
import sys

import cv2

from soarguide.cli import main

PAPER = ["--set", "detector.method=canny_hough"]   # these tests check the paper's method end to end


def test_json_lines_for_images_and_folders(samples_dir, capsys):
    assert main(["detect", str(samples_dir), "--json", *PAPER]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [l["source"].rsplit("/", 1)[-1] for l in lines] == ["clear.jpg", "cumulus.jpg", "veil.jpg"]
    cumulus = lines[1]
    assert len(cumulus["quadrants"]) == 16
    assert sum(q["cumuliform"] for q in cumulus["quadrants"]) == 2
    assert not any(q["cumuliform"] for q in lines[0]["quadrants"])


def test_unreadable_file_is_named_the_good_ones_processed_and_exit_2(samples_dir, tmp_path, capsys):
    broken = tmp_path / "broken.jpg"
    broken.write_bytes(b"not a jpeg")
    assert main(["detect", str(broken), str(samples_dir / "cumulus.jpg"), "--json"]) == 2
    captured = capsys.readouterr()
    assert "broken.jpg: cannot be read" in captured.err and len(captured.err.strip().splitlines()) == 1
    assert len(captured.out.splitlines()) == 1          # the good one is still processed and printed


def test_overrides_change_the_outcome(samples_dir, capsys):
    main(["detect", str(samples_dir / "cumulus.jpg"), "--json", "--set", "detector.decision.threshold=1000", *PAPER])
    out = json.loads(capsys.readouterr().out)
    assert not any(q["cumuliform"] for q in out["quadrants"])


def test_config_error_exits_2_without_traceback(samples_dir):
    proc = subprocess.run([sys.executable, "-m", "soarguide", "detect", str(samples_dir),
                           "--set", "detector.canny.upper=abc"], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "detector.canny.upper: expected a number" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_video_is_smoothed_across_frames_and_overlays_written(samples_dir, tmp_path, capsys):
    frame = cv2.imread(str(samples_dir / "cumulus.jpg"))
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (1024, 576))
    for _ in range(12):
        writer.write(frame)
    writer.release()
    out_dir = tmp_path / "overlays"
    assert main(["detect", str(video), "--json", "--out", str(out_dir), *PAPER]) == 0
    frames = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(frames) == 12 and frames[3]["source"].endswith("#3")
    s = [f["quadrants"][0]["score"] for f in frames]
    assert s[0] < s[-1]  # the Kalman filter starts low and builds up
    written = sorted(out_dir.glob("*.jpg"))
    assert len(written) == 12
    assert cv2.imread(str(written[0])).shape == (576, 1024, 3)


def test_shared_frame_gives_twelve_analysed_quadrants(shared_sky, capsys):
    frame = sorted((shared_sky / "frames").glob("*.jpg"))[0]
    assert main(["detect", str(frame), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["width"], out["height"]) == (1024, 576)
    assert sum(not q["excluded"] for q in out["quadrants"]) == 12
    assert sum(q["excluded"] for q in out["quadrants"]) == 4


def test_json_reports_the_source_size_and_explains_the_padding(samples_dir, tmp_path, capsys):
    """A 1024 x 432 crop (the shared frames' shape) is padded to 1024 x 576, and the line says so."""
    crop = tmp_path / "crop.jpg"
    cv2.imwrite(str(crop), cv2.imread(str(samples_dir / "cumulus.jpg"))[:432])
    assert main(["detect", str(crop), str(samples_dir / "cumulus.jpg"), "--json"]) == 0
    padded, full = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert (padded["source_width"], padded["source_height"], padded["width"], padded["height"]) == (1024, 432, 1024, 576)
    assert "padded at the bottom to 1024 x 576" in padded["padding"]
    assert padded["detector"] == "tile_classifier"
    assert (full["source_height"], full["height"]) == (576, 576) and "padding" not in full
