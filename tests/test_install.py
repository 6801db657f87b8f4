"""The package installs and finds its assets: from this checkout (editable) and from a wheel
built by `pip install .` into a fresh venv."""
import os
import subprocess
import sys
import sysconfig
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_committed_urdfs_match_the_generator():
    from rlman_ms import assets_gen

    assert assets_gen.main(["--check"]) == 0


def test_assets_found_from_source_checkout():
    from rlman_ms.assets import asset_dir, urdf_path

    assert asset_dir() == ROOT / "assets"
    assert urdf_path("dvrk_psm.urdf").is_file()
    with pytest.raises(FileNotFoundError, match="no_such.urdf"):
        urdf_path("no_such.urdf")


def test_wheel_in_fresh_venv_finds_assets(tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    # Dependencies come from this environment's site-packages (a plain path entry: its .pth
    # files, among them the editable rlman_ms, are not processed); rlman_ms itself only from the wheel.
    site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          capture_output=True, text=True, check=True).stdout.strip()
    Path(site, "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", str(ROOT)], check=True, cwd=tmp_path)
    script = textwrap.dedent("""
        import gymnasium as gym, rlman_ms
        from rlman_ms.assets import asset_dir
        assert "site-packages" in rlman_ms.__file__, rlman_ms.__file__
        assert asset_dir().name == "_assets", asset_dir()
        for env_id in rlman_ms.ENV_IDS:
            env = gym.make(env_id, obs_mode="state", render_backend="none")
            env.reset(seed=0)
            env.step(env.action_space.sample())
            env.close()
        print("ok", asset_dir())
    """)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([str(py), "-c", script], capture_output=True, text=True, cwd=tmp_path, env=env)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "ok" in out.stdout
