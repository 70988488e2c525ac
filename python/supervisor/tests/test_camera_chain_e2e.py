"""The camera chain end to end: the same twin (one true camera, one seed, open loop: the same jobs, the same
part, the same frames) measured by a daemon configured with the twin's TRUE camera and by one with the cell
YAML's (the drawn calibration error). Real processes (arcloop build, arcloopd, the twin) on loopback.

The twin's scene effects are off in this record (only the chain's calibration differs) and the check is the
base layer's raw heights (the store's plus the height offset calibrated on them): the arc is drawn
``arc_offset_mm`` above the plant's true surface, so a daemon with the true camera reads true + that offset;
a wrong calibration adds its error on top."""
from __future__ import annotations

import io
import json
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np

from arcloop.config.cell import load_cell_config
from arcloop.twin.camera_truth import TRUTH_FILE, SceneEffects, draw_camera_truth
from arcloop.twin.cell import TwinSettings
from arcloop.util.paths import CONFIG_DIR

from _processes import wait_gone

PART = CONFIG_DIR / "parts" / "bent_tube_45.yaml"
SEED = 5


def _base_layer_error(out: Path, daemon_camera: str) -> np.ndarray:
    r = subprocess.run([sys.executable, "-m", "arcloop", "build", str(PART), "--cell", "twin", "--mode", "open",
                        "--out", str(out), "--layers", "1", "--time-scale", "100", "--seed", str(SEED),
                        "--twin-daemon-camera", daemon_camera, "--json", "--no-live"],
                       capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr[-3000:]
    assert not wait_gone(out), "daemon or twin still running after the build"
    with sqlite3.connect(out / "build.sqlite") as c:
        state = c.execute("SELECT state FROM twin_state WHERE layer = 0").fetchone()[0]
        rows = c.execute("SELECT segment, height_mm FROM heights WHERE layer = 0 ORDER BY segment").fetchall()
        # the store holds the base layer's heights less the offset calibrated on them: add it back
        offset = json.loads(c.execute("SELECT value FROM meta WHERE key = 'height_offset_mm'").fetchone()[0])
    with np.load(io.BytesIO(state)) as z:
        truth = z["history"][-1]
    _check_previews_follow_the_recording(out)
    measured = np.array([np.nan if h is None else h for _, h in rows])
    return measured + offset - truth - TwinSettings().arc_offset_mm


def _check_previews_follow_the_recording(out: Path) -> None:
    """No live view: the daemon republishes only the frames the recording keeps (live.preview_every raised
    from 3 to record_frame_every, 30), and the recording still holds one in 30 of the frames it took."""
    import yaml
    from mcap.reader import make_reader

    from arcloop.live.foxglove_sink import TOPICS

    daemon = yaml.safe_load((out / "run" / "daemon_cell.yaml").read_text())
    assert daemon["live"]["preview_every"] == 30
    with sqlite3.connect(out / "build.sqlite") as c:
        frames_in = json.loads(c.execute("SELECT value FROM meta WHERE key = 'daemon_stats'").fetchone()[0])["frames_in"]
    with open(out / "build.mcap", "rb") as f:
        s = make_reader(f).get_summary()
    images = sum(n for cid, n in s.statistics.channel_message_counts.items()
                 if s.channels[cid].topic == TOPICS["image"])
    assert frames_in > 300 and 0.8 * frames_in / 30 <= images <= frames_in / 30 + 1, (frames_in, images)


def test_a_daemon_with_the_true_camera_measures_better_than_one_with_the_drawn_calibration(tmp_path):
    truth = draw_camera_truth(load_cell_config(CONFIG_DIR / "cell.yaml").camera, SEED)
    truth.scene = SceneEffects()                 # the chain only: no wander, spatter, reflection, drops
    truth.true.time_offset_s = 0.0               # the daemon has no key for it: the same in both
    errors = {}
    for cam in ("true", "configured"):
        (tmp_path / cam / "run").mkdir(parents=True)
        truth.write(tmp_path / cam / "run" / TRUTH_FILE)
        errors[cam] = _base_layer_error(tmp_path / cam, cam)
    ok = np.isfinite(errors["true"]) & np.isfinite(errors["configured"])
    assert ok.sum() >= 40
    rms = {k: float(np.sqrt(np.mean(v[ok] ** 2))) for k, v in errors.items()}
    # the true camera: what is left is the tracker's sub-pixel centroid and the segment averaging
    assert rms["true"] < 0.1, rms
    # the drawn calibration error (intrinsics, distortion, hand-eye of this seed) is several times that
    assert rms["configured"] > 3 * rms["true"] and rms["configured"] > 0.2, rms
    # the part of it that varies along the path survives the height-offset calibration, too
    spread = {k: float(np.std(v[ok])) for k, v in errors.items()}
    assert spread["configured"] > spread["true"], spread
    print(f"base layer, raw heights - true - arc offset: RMS {rms}, std {spread}")
    # and the build folder records the truth the twin ran with
    on_disk = json.loads((tmp_path / "configured" / "run" / TRUTH_FILE).read_text())
    assert on_disk["true"]["fx"] == truth.true.fx and on_disk["scene"]["arc_wander_mm"] == 0.0
