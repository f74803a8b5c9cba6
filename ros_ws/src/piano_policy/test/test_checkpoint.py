import fractions

import numpy as np
import pytest
import torch

from piano_policy import checkpoint
from piano_policy.checkpoint import CheckpointError
from piano_policy.layout import LayoutError
from piano_policy.policy import Policy


@pytest.fixture
def saved(tmp_path, layout, small_network):
    policy = Policy.fresh(layout, small_network("rnn"), seed=3)
    path = tmp_path / "policy.pt"
    policy.save(path)
    return policy, path


def test_round_trip_gives_the_same_actions(saved, layout, observations):
    policy, path = saved
    loaded = Policy.from_checkpoint(path, layout=layout, network=policy.network)
    obs = observations(layout, 4, seed=0)
    assert np.array_equal(loaded.act(obs), policy.act(obs))
    action = loaded.act(obs[0])
    assert action.shape == (45,) and action.dtype == np.float32
    assert np.abs(action).max() <= 1.0
    for a, b in zip(policy.actor.state_dict().values(), loaded.actor.state_dict().values()):
        assert torch.equal(a, b)


def test_sampled_actions_follow_the_generator(saved, layout, observations):
    policy, _ = saved
    obs = observations(layout, 1, seed=0)[0]
    first = policy.act(obs, deterministic=False, generator=torch.Generator().manual_seed(1))
    again = policy.act(obs, deterministic=False, generator=torch.Generator().manual_seed(1))
    other = policy.act(obs, deterministic=False, generator=torch.Generator().manual_seed(2))
    assert np.array_equal(first, again) and not np.array_equal(first, other)
    assert not np.array_equal(first, policy.act(obs))


def test_a_checkpoint_of_another_architecture_is_refused(saved, small_network):
    _, path = saved
    with pytest.raises(CheckpointError, match=r"architecture: encoder='rnn' \(expected 'mlp'\)"):
        Policy.from_checkpoint(path, network=small_network("mlp"))
    with pytest.raises(CheckpointError, match="recurrent_size=32"):
        Policy.from_checkpoint(path, network=small_network("rnn", recurrent_size=64))


def test_a_checkpoint_of_another_observation_size_is_refused(saved, piano_layout):
    _, path = saved
    with pytest.raises(CheckpointError, match="1130 values .* but these have 685 values"):
        Policy.from_checkpoint(path, layout=piano_layout(lookahead=5))
    policy = Policy.from_checkpoint(path)
    with pytest.raises(LayoutError, match="does not fit"):
        policy.act(np.zeros(685, np.float32))


def test_a_checkpoint_of_another_action_size_is_refused(saved):
    _, path = saved
    with pytest.raises(CheckpointError, match="acts on 45 actuators, but these have 39"):
        Policy.from_checkpoint(path, action_dim=39)
    assert Policy.from_checkpoint(path, action_dim=45).action_dim == 45


def test_corrupt_truncated_and_foreign_files_are_refused_in_one_line_of_ours(saved, tmp_path):
    _, path = saved
    data = path.read_bytes()
    cases = {
        "notes.txt": (b"a text file, not weights\n", "is not a torch checkpoint file"),
        "garbage.pt": (b"\x00not a checkpoint" * 10, "is not a torch checkpoint file"),
        "truncated.pt": (data[: len(data) // 2], "is a corrupt torch file (truncated or damaged)"),
        "empty.pt": (b"", "is empty"),
    }
    for name, (content, reason) in cases.items():
        (tmp_path / name).write_bytes(content)
        with pytest.raises(CheckpointError) as error:
            Policy.from_checkpoint(tmp_path / name)
        assert str(error.value) == f"checkpoint {tmp_path / name} {reason}"
    torch.save({"weights": torch.zeros(2)}, tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="is not a piano_policy"):
        Policy.from_checkpoint(tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="no checkpoint at"):
        Policy.from_checkpoint(tmp_path / "missing.pt")


def test_loading_never_unpickles_code(tmp_path):
    # weights_only=True refuses arbitrary objects instead of constructing them
    torch.save({"format": checkpoint.FORMAT, "x": fractions.Fraction(1, 3)}, tmp_path / "c.pt")
    with pytest.raises(CheckpointError, match="holds objects other than tensors and plain data"):
        checkpoint.load(tmp_path / "c.pt")


def test_weights_that_do_not_fit_are_refused(saved, tmp_path):
    policy, path = saved
    payload = checkpoint.load(path)
    payload["actor"] = {k: v[..., :1] for k, v in payload["actor"].items()}
    checkpoint.save(tmp_path / "bad.pt", payload)
    with pytest.raises(CheckpointError, match="actor weights do not fit"):
        Policy.from_checkpoint(tmp_path / "bad.pt")


def test_a_failed_save_leaves_the_old_file_and_no_temporary(saved):
    _, path = saved
    before = path.read_bytes()

    def fail(file):
        file.write(b"partial")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        checkpoint.atomic_write(path, fail)
    assert path.read_bytes() == before
    assert [p.name for p in path.parent.iterdir()] == [path.name]
