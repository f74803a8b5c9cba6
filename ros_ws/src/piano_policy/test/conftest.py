"""Shared fixtures of the piano_policy tests: the real piano layout, small nets, observations."""

import os
from pathlib import Path

import numpy as np
import pytest

from piano_policy.layout import ObservationLayout
from piano_policy.networks import NetworkConfig
from piano_sim.observation import observation_space


def _piano_layout(lookahead: int = 10, action_reward: bool = False) -> ObservationLayout:
    ranges = np.tile([-1.0, 1.0], (45, 1)) if action_reward else None
    return ObservationLayout.from_space(observation_space(lookahead, 26, ranges))


def _small_network(encoder: str, **changes) -> NetworkConfig:
    sizes = dict(hidden_dims=(32, 32), recurrent_size=32, attention_size=16, attention_heads=2)
    return NetworkConfig(encoder=encoder, **{**sizes, **changes})


def _observations(layout: ObservationLayout, count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1.5, 1.5, (count, layout.size)).astype(np.float32)
    for name in ("goal", "fingering"):
        part = layout.slices[name]
        obs[:, part] = rng.random((count, part.stop - part.start)) < 0.1
    return obs


@pytest.fixture
def piano_layout():
    """Factory of the layout of piano_sim's observation space (lookahead, action_reward)."""
    return _piano_layout


@pytest.fixture
def layout() -> ObservationLayout:
    """The default piano layout: L = 10, 1130 values."""
    return _piano_layout()


@pytest.fixture
def small_network():
    """Factory of a fast architecture of an encoder (narrow layers, same structure)."""
    return _small_network


@pytest.fixture
def observations():
    """Factory of plausible flat observations: 0/1 goal and fingering, other values in ±1.5."""
    return _observations


@pytest.fixture(scope="session")
def subprocess_env():
    """Environment for CLI subprocesses: the packages of this workspace importable."""
    import piano_eval
    import piano_graph
    import piano_policy
    import piano_score
    import piano_sim

    roots = [
        str(Path(m.__file__).resolve().parents[1])
        for m in (piano_policy, piano_sim, piano_score, piano_eval, piano_graph)
    ]
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([*roots, env.get("PYTHONPATH", "")])
    return env
