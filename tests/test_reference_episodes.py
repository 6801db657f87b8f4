"""The episodes a seed gives do not change unnoticed: 3 expert episodes per task against the
stored reference (tests/reference_episodes.py; one recording per CPU family, see its doc)."""
import numpy as np
import pytest

import rlman_ms
from reference_episodes import record, stored_paths


@pytest.fixture(scope="module")
def references():
    out = {}
    for path in stored_paths():
        with np.load(path) as data:
            out[path.name] = {k: data[k] for k in data.files}
    return out


def mismatch(now, stored, env_id):
    """None where the fresh recording equals the stored one, else what differs first."""
    stored = {k[len(env_id) + 1:]: v for k, v in stored.items() if k.startswith(env_id + "/")}
    if sorted(now) != sorted(stored):
        return "different steps or info keys"
    for key, value in stored.items():
        if now[key].shape != value.shape:
            return f"{key}: episode length or width changed ({now[key].shape} != {value.shape})"
        if not np.allclose(now[key], value, rtol=1e-6, atol=1e-6):
            return f"{key}: max abs difference {np.max(np.abs(now[key] - value)):.3g}"
    return None


@pytest.mark.parametrize("env_id", rlman_ms.ENV_IDS)
def test_expert_episodes_match_the_stored_reference(env_id, references):
    now = record(env_id)
    found = {name: mismatch(now, stored, env_id) for name, stored in references.items()}
    assert None in found.values(), f"{env_id} matches no stored recording: {found}"


def test_a_changed_episode_matches_no_recording(references):
    env_id = rlman_ms.ENV_IDS[0]
    now = record(env_id, seeds=(0,))
    changed = {k: v.copy() for k, v in now.items()}
    changed["0/obs"][-1] += 1e-3  # the last observation, a millimetre off
    seed0 = [{k: v for k, v in stored.items() if k.startswith(f"{env_id}/0/")} for stored in references.values()]
    matching = [stored for stored in seed0 if mismatch(now, stored, env_id) is None]
    assert matching
    assert all(mismatch(changed, stored, env_id) is not None for stored in seed0)
    # against the recordings this machine matches, the difference found is the one made
    assert all("0/obs" in mismatch(changed, stored, env_id) for stored in matching)
