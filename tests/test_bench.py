"""The throughput bench reports the machine, steps/s against PickCube-v1 and the PhysX share."""
import json


def test_bench_reports_rates_ratios_and_the_physx_share(tmp_path, capsys):
    from rlman_ms.bench import main

    out = tmp_path / "bench.json"
    assert main(["--steps", "30", "--env-ids", "RlmanReachRail-v1", "--configs", "state/joint_delta_pos", "--json", str(out)]) == 0
    table = capsys.readouterr().out
    assert "machine:" in table and "cores" in table and "threads" in table
    assert "| RlmanReachRail-v1 |" in table and "x) |" in table and "PhysX share" in table
    data = json.loads(out.read_text())
    assert data["machine"]["cores"] >= 1
    for env_id in ("PickCube-v1", "RlmanReachRail-v1"):
        assert data["steps_per_s"][env_id]["state/joint_delta_pos"] > 0
        assert 0.0 < data["physx_share"][env_id]["state/joint_delta_pos"] < 1.0


def test_frame_breakdown_reports_capture_times_by_resolution(tmp_path, capsys):
    from rlman_ms.bench import FRAME_SIZES, main

    out = tmp_path / "frames.json"
    assert main(["--frame-breakdown", "--env-ids", "RlmanReachRail-v1", "--json", str(out)]) == 0
    assert "| RlmanReachRail-v1 |" in capsys.readouterr().out
    row = json.loads(out.read_text())["capture_ms"]["RlmanReachRail-v1"]
    assert set(row) == {f"{w}x{h}" for w, h in FRAME_SIZES} | {"320x240 robot only"}
    assert all(ms > 0 for ms in row.values())
