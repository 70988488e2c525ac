"""The twin deposits what the controller executed: a layer stopped mid-way (HOLD then servo off, as the
supervisor stops a cell) deposits only the stretch the arc burnt on, in travel order, a split layer (parts
under a parent) too; a move the station slows deposits at the speed executed, not its V=; the base layer is
deposited from its own job (its speed and the feed of its ASF# number); a job without ARCON deposits
nothing while the camera keeps streaming. The twin cell runs its real emulator, driven over the DX200
protocols (FTP, port-80 commands); the camera publishes over Zenoh on loopback."""
from __future__ import annotations

import re
import time

import numpy as np
import pytest

from arcloop.config.cell import load_cell_config
from arcloop.config.process import load_process
from arcloop.dx200 import constants as dx
from arcloop.dx200.client import Dx200Client
from arcloop.inform import WriterConfig, layer_job_from_plan, parse_job, write_layer_job
from arcloop.plan import planner
from arcloop.twin.cell import TwinCell, TwinSettings, table_height_mm, welding_lines
from arcloop.twin.plant import MeasurementNoise, Plant, PlantParams, default_plant_params
from arcloop.util.paths import REPO

pytestmark = pytest.mark.filterwarnings("ignore:The (asyncore|asynchat) module is deprecated:DeprecationWarning")
N = 48
SEG = np.pi
WRITER = WriterConfig(v_min_mm_s=3.0, v_max_mm_s=17.0)


def quiet(**kw) -> PlantParams:
    base = dict(bead_noise_log_sigma=0.0, measurement=MeasurementNoise(0, 0, 1, 0), samples_per_segment=4)
    base.update(kw)
    return PlantParams(**base)


# ---- the plant ---------------------------------------------------------------------------------------
def test_a_partial_layer_deposits_only_the_welded_stretch_in_travel_order():
    v = np.linspace(5.0, 11.0, N)
    p = quiet(reflow=0.2, start_deficit=0.5, tau_s=300.0, hot_energy_j=5e4)
    total = N * SEG
    full = Plant(p, N, SEG)
    full.deposit_layer(v, -1, noise=False)
    part = Plant(p, N, SEG)
    cut = 0.4 * total + 0.3 * SEG                       # 19.5 segments of the reverse travel, into segment 28
    res = part.deposit_layer(v, -1, noise=False, welded_length_mm=cut)
    h, hf = part.segment_heights(), full.segment_heights()
    # reverse travel: segments 47 .. 29 welded whole, 28 cut, 27 .. 0 never reached
    assert np.all(h[:28] == 0.0), "nothing past the stop"
    assert np.all(h[29:] > 1.0) and 0 < h[28] < h[29]
    # a segment away from the stop (as far as the reflow reaches) it is the full layer's bead (up to the
    # travel's first segment, 47, the closed path's neighbour of segment 0, which the full layer reached)
    np.testing.assert_allclose(h[30:47], hf[30:47], rtol=1e-12)
    # the crater fill (stop excess) sits where the arc stopped, not at the layer's end
    q = dict(p.__dict__, stop_excess=0.3)
    crater = Plant(PlantParams(**q), N, SEG)
    crater.deposit_layer(v, -1, noise=False, welded_length_mm=cut)
    assert crater.segment_heights()[29] > 1.05 * h[29]
    assert res.welded_mm == pytest.approx(cut, rel=1e-12)
    # the arc burnt for the welded stretch only: theta = P tau (1 - e^-t/tau), t = its length at its speeds
    sp = np.repeat(v, 4)[::-1]
    ds = SEG / 4
    t = float(np.sum(np.clip((cut - np.arange(N * 4) * ds) / ds, 0, 1) * ds / sp))
    assert res.duration_s == pytest.approx(t, rel=1e-12)
    assert part.theta_j == pytest.approx(1000.0 * 300.0 * (1 - np.exp(-t / 300.0)), rel=1e-9)
    assert part.theta_j < full.theta_j
    # a stretch in the middle (a resume from `cut` on): the arc start deficit sits at its start
    rest = Plant(p, N, SEG)
    rest.deposit_layer(v, -1, noise=False, welded_from_mm=cut)
    hr = rest.segment_heights()
    assert np.all(hr[29:] == 0.0) and np.all(hr[:28] > 0.0)
    assert hr[27] < 0.9 * hf[27]                         # the restart's deficit
    with pytest.raises(ValueError, match="welded"):
        rest.deposit_layer(v, 1, welded_length_mm=float("nan"))


def test_the_bead_scales_with_the_feed_by_the_feed_exponent():
    v = np.full(N, 6.0)
    cold = dict(arc_power_w=0.0, initial_energy_j=0.0)
    ref = Plant(quiet(**cold), N, SEG).deposit_layer(v, 1, noise=False).dh_mm
    at160 = Plant(quiet(**cold), N, SEG).deposit_layer(v, 1, noise=False, feed_ipm=160.0).dh_mm
    at250 = Plant(quiet(**cold), N, SEG).deposit_layer(v, 1, noise=False, feed_ipm=250.0).dh_mm
    sq = Plant(quiet(feed_exponent=0.5, **cold), N, SEG).deposit_layer(v, 1, noise=False, feed_ipm=250.0).dh_mm
    np.testing.assert_allclose(at160, ref, rtol=1e-12)
    np.testing.assert_allclose(at250, ref * 250.0 / 160.0, rtol=1e-12)
    np.testing.assert_allclose(sq, ref * np.sqrt(250.0 / 160.0), rtol=1e-12)
    with pytest.raises(ValueError, match="feed_ipm"):
        Plant(quiet(), N, SEG).deposit_layer(v, 1, feed_ipm=0.0)


# ---- the twin cell -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def plan():
    return planner.plan_part(planner.load_part(REPO / "config/parts/bent_tube_45.yaml"),
                             load_process(REPO / "config/process/er4043_160ipm_hot.yaml"))


def _client(cell: TwinCell) -> Dx200Client:
    return Dx200Client("127.0.0.1", cell.emu.ports["command_port"], cell.emu.ports["ftp_port"], timeout_s=3.0)


def _upload(c: Dx200Client, written) -> None:
    for f, text in written.files.items():
        c.upload_job(f, text)


def _run_and_hold_at(c: Dx200Client, written, at: set[tuple[str, int]]) -> None:
    """Uploads and starts the layer's job, waits until it executes one of the (job, line)s ``at``, then
    stops it as the supervisor does: HOLD, then servo off."""
    _upload(c, written)
    c.svon(True)
    c.start(written.main)
    deadline = time.monotonic() + 30
    while True:
        q = c.rjseq()
        if (q.job.upper(), q.line) in at:
            break
        assert time.monotonic() < deadline
        time.sleep(0.002)
    c.hold(True)
    c.svon(False)


def _ref_plant(cell: TwinCell, params: PlantParams) -> Plant:
    """A plant like the twin's at its start (same seed, the bare table)."""
    ref = Plant(params, cell.plan.n_segments, cell.plant.segment_length_mm, seed=cell.s.seed)
    ref.set_surface(np.full(cell.plan.n_segments, table_height_mm(cell.plan)))
    return ref


def test_hold_mid_layer_deposits_the_layer_up_to_where_the_arc_went_out(plan):
    layer = 1
    params = default_plant_params()
    cell = TwinCell(load_cell_config(REPO / "config/cell.yaml"), plan, params, None, None,
                    TwinSettings(time_scale=40.0))
    written = write_layer_job(layer_job_from_plan(plan, layer), WRITER)
    job = parse_job(written.files[written.main + ".JBI"])
    lines = welding_lines(job, plan.n_segments)
    assert lines == [line for _, line in written.segment_lines]
    before = cell.plant.segment_heights()
    cell.emu.start()
    try:
        with _client(cell) as c:
            _run_and_hold_at(c, written, {(written.main.upper(), line) for line in lines[20:30]})
            stopped = c.rjseq()
            st = cell.status()
            mid = cell.plant.segment_heights()
            # the same job again, to its end (a re-weld): a whole layer on top of the partial one
            c.hold(False)
            c.svon(True)
            c.start(written.main)
            c.wait_until(lambda s: not s.running, 60, 0.02)
            again = cell.status()
    finally:
        cell.emu.stop()
    k = lines.index(stopped.line)                            # the welding move the torch was in
    pi, si = plan.traversal(layer)
    seg_len = cell.plant.segment_length_mm[si]
    part = st["partial_layers"][str(layer)]
    assert part["reason"] == "hold" and part["line"] == stopped.line and st["layers"] == 1
    assert seg_len[:k].sum() <= part["welded_mm"] <= seg_len[:k + 1].sum()
    assert part["length_mm"] == pytest.approx(seg_len.sum(), rel=1e-12)
    # in travel order: the segments welded are raised, the ones after the hold point are as before
    welded, untouched = si[2:k], si[k + 1:]                  # (the first two: the arc start's deficit)
    assert np.all(mid[welded] > before[welded] + 0.5)
    assert np.array_equal(mid[untouched], before[untouched])
    # exactly the plant's partial layer at the job's speeds and feed (ASF#216: 160 ipm)
    ref = _ref_plant(cell, params)
    v_path = np.empty(plan.n_segments)
    v_path[si] = [job.instructions[line].motion.speed for line in lines]
    ref.deposit_layer(v_path, int(plan.directions[layer]), planned_surface_mm=np.asarray(plan.h_d[0], float),
                      feed_ipm=160.0, welded_length_mm=part["welded_mm"])
    np.testing.assert_allclose(mid, ref.segment_heights(), rtol=1e-12)
    # the re-weld: a second layer in the history, the partial record gone, every segment raised
    assert again["layers"] == 2 and str(layer) not in again["partial_layers"]
    assert np.all(cell.plant.segment_heights()[untouched] > before[untouched] + 0.5)
    # the twin never moved the camera robot itself (no camera job ran): it is where the twin started it
    assert np.array_equal(cell.emu.snapshot().robot2_q, cell.camera_q[0])


def test_the_base_layer_is_deposited_from_its_own_job(plan):
    params = default_plant_params()
    cell = TwinCell(load_cell_config(REPO / "config/cell.yaml"), plan, params, None, None,
                    TwinSettings(time_scale=100.0))
    base = layer_job_from_plan(plan, 0, feed_ipm=250.0)
    assert bool(plan.is_base[0]) and base.weld_condition == dx.weld_condition_number(250.0) == 225
    written = write_layer_job(base, WRITER)
    assert table_height_mm(plan) == pytest.approx(0.0, abs=1e-12)   # flattened: the table is 0, the base top 4
    cell.emu.start()
    try:
        with _client(cell) as c:
            _upload(c, written)
            c.svon(True)
            c.start(written.main)
            c.wait_until(lambda s: not s.running, 60, 0.02)
    finally:
        cell.emu.stop()
    h = cell.plant.segment_heights()
    ref = _ref_plant(cell, params)
    v = np.asarray(plan.v_nom[0], float)
    ref.deposit_layer(v, int(plan.directions[0]), planned_surface_mm=np.zeros(plan.n_segments), feed_ipm=250.0)
    np.testing.assert_allclose(h, ref.segment_heights(), rtol=1e-12)
    at160 = _ref_plant(cell, params)
    at160.deposit_layer(v, int(plan.directions[0]), planned_surface_mm=np.zeros(plan.n_segments))
    # same speeds, same noise, a flat table: the higher feed's bead is 250/160 as high (feed_exponent 1)
    assert np.mean(h) / np.mean(at160.segment_heights()) == pytest.approx(250.0 / 160.0, rel=1e-9)
    print(f"base layer from its job (5 mm/s, 250 ipm): mean {np.mean(h):.2f} mm, median {np.median(h):.2f} mm, "
          f"min {np.min(h):.2f} (arc start), max {np.max(h):.2f} mm; the plan's base top {plan.h_d[0].mean():.2f} mm")
    assert 0.6 * plan.base_thickness_mm < np.median(h) < 1.2 * plan.base_thickness_mm
    assert cell.status()["layers"] == 1 and not cell.status()["partial_layers"]


def test_a_dry_run_deposits_nothing_and_the_camera_still_streams(plan):
    from arcloop.bus.keys import Keys
    from arcloop.bus.session import open_session
    from arcloop.config.cell import ZenohConfig
    from arcloop.bus import frames
    from arcloop.util.netutil import free_tcp_port

    layer, fps = 3, 30.0
    port = free_tcp_port()
    a = open_session(ZenohConfig(mode="peer", listen=[f"tcp/127.0.0.1:{port}"], multicast_scouting=False))
    b = open_session(ZenohConfig(mode="peer", connect=[f"tcp/127.0.0.1:{port}"], multicast_scouting=False))
    cfg = load_cell_config(REPO / "config/cell.yaml")
    got: list[bytes] = []
    sub = b.declare_subscriber(Keys(cfg.cell).camera_frame, lambda s: got.append(s.payload.to_bytes()))
    from arcloop.twin.camera_truth import draw_camera_truth

    # the ideal camera: its stamps are the frame instants exactly (the drawn chain adds its offset and jitter)
    cell = TwinCell(cfg, plan, default_plant_params(), a, None,
                    TwinSettings(time_scale=40.0, fps=fps, camera_truth=draw_camera_truth(cfg.camera, 0, "none")))
    written = write_layer_job(layer_job_from_plan(plan, layer), WRITER)
    text = written.files[written.main + ".JBI"]
    dry = "".join(ln for ln in text.splitlines(keepends=True) if not re.match(r"ARCO[NF]\b", ln))
    assert dry != text and "ARCON" not in dry
    before = cell.plant.segment_heights()
    ends: list[float] = []
    cell.emu.on_segment(lambda ev: ends.append(ev.time_s) if ev.kind == "end" else None)
    cell.renderer.config.dropout_probability = 0.0   # every frame delivered: the last one is the one after the job
    time.sleep(0.3)
    cell.start()
    try:
        with _client(cell) as c:
            c.upload_job(written.main + ".JBI", dry)
            c.svon(True)
            c.start(written.main)
            c.wait_until(lambda s: not s.running, 60, 0.02)
        run_s = cell.emu.sim_time
        deadline = time.monotonic() + 5
        while len(got) < cell.frames_sent and time.monotonic() < deadline:
            time.sleep(0.02)
        st = cell.status()
    finally:
        cell.stop()
        sub.undeclare()
        b.close()
        a.close()
    assert st["layers"] == 0 and np.array_equal(cell.plant.segment_heights(), before)
    heads = [frames.decode_frame(m)[0] for m in got]
    assert len(heads) == cell.frames_sent and len(heads) > 0.9 * run_s * fps
    assert not any(h.flags & frames.FLAG_ARC_ON for h in heads)
    assert {h.layer for h in heads} == {layer}
    welding = set(welding_lines(parse_job(dry), plan.n_segments))
    assert len(welding & {h.job_line for h in heads}) > 0.9 * len(welding)   # frames through the whole job
    # Each frame shows the cell at its own instant: one frame period apart exactly (the clock steps are
    # 20 ms of controller time here; frames rendered at the clock's steps would be 20 or 40 ms apart),
    # and the camera streams on after the job stopped up to its first frame more than 1 ms after the
    # state packet that showed the stop (the end of the clock step the job ended in).
    t = np.array([h.timestamp_ns for h in heads], np.int64)
    assert np.all(np.abs(np.diff(t) - 1e9 / fps) <= 2) and st["frames_dropped"] == 0
    job_end_ns, step_ns = max(ends) * 1e9, cell.emu._clock.dt * 1e9
    assert job_end_ns + 1e6 < t[-1] <= job_end_ns + step_ns + 1e6 + 1e9 / fps + 2
    assert t[-2] <= job_end_ns + step_ns + 1e6


def _run_to_end(cell: TwinCell, written, main: str | None = None, files: dict[str, str] | None = None) -> None:
    with _client(cell) as c:
        for f, text in (files or written.files).items():
            c.upload_job(f, text)
        c.svon(True)
        c.start(main or written.main)
        c.wait_until(lambda s: not s.running, 60, 0.02)


def test_a_split_layer_held_in_its_second_part_deposits_exactly_what_was_welded(plan):
    """A layer split into parts under a parent (the arc on across the CALLs): the twin follows the welding
    moves through the parts; a HOLD in the second part leaves exactly the stretch welded up to there."""
    layer = 1
    params = default_plant_params()
    cell = TwinCell(load_cell_config(REPO / "config/cell.yaml"), plan, params, None, None,
                    TwinSettings(time_scale=40.0))
    written = write_layer_job(layer_job_from_plan(plan, layer), WriterConfig(v_min_mm_s=3.0, v_max_mm_s=17.0,
                                                                             max_lines=40))
    parts = sorted(f[:-4] for f in written.files if f[:-4] != written.main)
    assert len(parts) >= 2, written.files.keys()
    seg_lines = list(written.segment_lines)                  # (part, line) of each segment, travel order
    second = [key for key in seg_lines if key[0] == parts[1]]
    pi, si = plan.traversal(layer)
    events: list = []
    cell.emu.on_segment(lambda ev: events.append(ev) if ev.kind == "start" else None)
    before = cell.plant.segment_heights()
    cell.emu.start()
    try:
        with _client(cell) as c:
            _run_and_hold_at(c, written, set(second[len(second) // 2:]))
            st = cell.status()
            mid = cell.plant.segment_heights()
    finally:
        cell.emu.stop()
    part = st["partial_layers"][str(layer)]
    assert part["reason"] == "hold" and part["job"].upper() == parts[1] and st["layers"] == 1
    k = seg_lines.index((part["job"].upper(), part["line"]))   # the move under way, in travel order
    assert k > len([key for key in seg_lines if key[0] == parts[0]])   # past the first part's moves
    seg_len = cell.plant.segment_length_mm[si]
    assert seg_len[:k].sum() <= part["welded_mm"] <= seg_len[:k + 1].sum()
    assert np.array_equal(mid[si[k + 1:]], before[si[k + 1:]])
    # exactly the plant's partial layer at the speeds the controller executed (its moves' length / time)
    by_key = {(ev.job.upper(), ev.line): ev.length_mm / ev.duration_s for ev in events if ev.duration_s > 0}
    jobs = {name: parse_job(text) for name, text in ((f[:-4], t) for f, t in written.files.items())}
    v_path = np.empty(plan.n_segments)
    for j, (name, line) in enumerate(seg_lines):
        v_path[si[j]] = by_key.get((name, line), jobs[name].instructions[line].motion.speed)
    ref = _ref_plant(cell, params)
    ref.deposit_layer(v_path, int(plan.directions[layer]), planned_surface_mm=np.asarray(plan.h_d[0], float),
                      feed_ipm=160.0, welded_length_mm=part["welded_mm"])
    np.testing.assert_allclose(mid, ref.segment_heights(), rtol=1e-12)


def test_a_move_the_station_slows_deposits_at_the_speed_executed(plan):
    """A welding move whose time the station's joint speed sets (+MOVJ VJ= far below what V= needs) runs
    slower than its V=: the twin deposits that segment at the executed speed (TCP length / time)."""
    layer, k_slow = 2, 10
    params = default_plant_params()
    cell = TwinCell(load_cell_config(REPO / "config/cell.yaml"), plan, params, None, None,
                    TwinSettings(time_scale=100.0))
    written = write_layer_job(layer_job_from_plan(plan, layer), WRITER)
    name, line = written.segment_lines[k_slow]
    text = written.files[name + ".JBI"].splitlines(keepends=True)
    fl = parse_job("".join(text)).instructions[line].file_line
    j = fl - 1                                                # file_line counts from 1
    ec = re.search(r"\+MOVJ (EC\d+) VJ=", text[j])
    assert ec, text[j]
    text[j] = re.sub(r"VJ=[0-9.]+", "VJ=0.02", text[j])
    # the station turns its second axis by 200 pulses in this move (it stands still within a planned layer)
    for n, ln in enumerate(text):
        if ln.startswith(ec.group(1) + "="):
            a, b = ln.split("=")[1].strip().split(",")
            text[n] = f"{ec.group(1)}={a},{int(b) + 200}\r\n"
    files = {name + ".JBI": "".join(text)}
    job = parse_job(files[name + ".JBI"])
    events: list = []
    cell.emu.on_segment(lambda ev: events.append(ev) if ev.kind == "start" else None)
    cell.emu.start()
    try:
        _run_to_end(cell, written, files=files)
    finally:
        cell.emu.stop()
    executed = {(e.job.upper(), e.line): e.length_mm / e.duration_s for e in events if e.duration_s > 0}
    v_cmd = job.instructions[line].motion.speed
    assert executed[(name, line)] < 0.8 * v_cmd, (executed[(name, line)], v_cmd)   # the station set the time
    pi, si = plan.traversal(layer)
    planned = np.asarray(plan.h_d[layer - 1], float)
    v_job = np.empty(plan.n_segments)
    v_job[si] = [job.instructions[ln].motion.speed for _, ln in written.segment_lines]
    v_exec = v_job.copy()
    v_exec[si] = [executed.get(key, v_job[si[k]]) for k, key in enumerate(written.segment_lines)]
    exact = _ref_plant(cell, params)
    exact.deposit_layer(v_exec, int(plan.directions[layer]), planned_surface_mm=planned, feed_ipm=160.0)
    np.testing.assert_allclose(cell.plant.segment_heights(), exact.segment_heights(), rtol=1e-12)
    at_v = _ref_plant(cell, params)
    at_v.deposit_layer(v_job, int(plan.directions[layer]), planned_surface_mm=planned, feed_ipm=160.0)
    seg = si[k_slow]
    assert cell.plant.segment_heights()[seg] > at_v.segment_heights()[seg] + 0.1   # slower: a taller bead
