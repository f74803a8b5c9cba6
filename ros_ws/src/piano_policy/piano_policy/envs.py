"""The environments a training run steps: named by a spec, flat, canonical, resumable.

``piano`` builds ``piano_sim.env.make_env(piece, seed=..., **options)``; ``gymnasium:ID`` builds
``gymnasium.make(ID)`` (e.g. ``gymnasium:Pendulum-v1``). Each env is wrapped to give flat float32
observations in the layout's order and take canonical actions in [-1, 1]. Every episode is
reset with a seed derived from (run seed, env, episode), so an episode in progress can be rebuilt
after a restart by resetting with its seed and replaying its actions.
"""

import ast
import functools

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AsyncVectorEnv, AutoresetMode

from piano_policy.layout import ObservationLayout

PIANO = "piano"
GYMNASIUM_PREFIX = "gymnasium:"
TRAIN, EVAL = 0, 1  # seed streams


class EnvSpecError(ValueError):
    """Raised when an environment spec, option or piece cannot make an environment."""


def parse_options(items) -> dict:
    """``KEY=VALUE`` strings as a dict; values are Python literals where they parse as one.

    Raises:
        EnvSpecError: an item has no ``=``.
    """
    options = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise EnvSpecError(f"env option {item!r} is not KEY=VALUE")
        try:
            options[key] = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            options[key] = text
    return options


def episode_seed(seed: int, stream: int, index: int, episode: int) -> int:
    """The reset seed of an episode: a hash of (run seed, TRAIN or EVAL, env index, episode)."""
    sequence = np.random.SeedSequence(seed, spawn_key=(stream, index, episode))
    return int(sequence.generate_state(1, np.uint32)[0])


class CanonicalEnv(gymnasium.Wrapper):
    """Flat float32 observations (sorted keys for a Dict) and actions in [-1, 1].

    Args:
        env: the environment (Dict or Box observations, Box actions).
        index: this env's position in its batch (selects its plan in :meth:`replay`).
    """

    def __init__(self, env: gymnasium.Env, index: int = 0):
        super().__init__(env)
        if not isinstance(env.action_space, spaces.Box):
            raise EnvSpecError(f"the action space must be a Box, got {env.action_space}")
        self.index = index
        self.layout = ObservationLayout.from_space(env.observation_space)
        self._keys = (
            sorted(env.observation_space)
            if isinstance(env.observation_space, spaces.Dict)
            else None
        )
        low, high = env.action_space.low, env.action_space.high
        if not (np.isfinite(low).all() and np.isfinite(high).all()):
            raise EnvSpecError("the action space must be bounded")
        self._scale = None if (low == -1).all() and (high == 1).all() else (low, high)
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.layout.size,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, env.action_space.shape, np.float32)

    def reset(self, *, seed=None, options=None):
        observation, info = self.env.reset(seed=seed, options=options)
        return self._flat(observation), info

    def step(self, action):
        # The piano env takes the canonical action itself and converts it with
        # piano_sim.actions.canonical_to_actuator, the policy node's conversion too.
        action = np.clip(np.asarray(action, np.float32), -1.0, 1.0)
        if self._scale is not None:
            from piano_sim.actions import canonical_to_actuator

            low, high = self._scale
            action = canonical_to_actuator(action, np.stack([low, high], axis=1)).astype(low.dtype)
        observation, reward, terminated, truncated, info = self.env.step(action)
        return self._flat(observation), float(reward), terminated, truncated, info

    def replay(self, plans: dict) -> np.ndarray | None:
        """Rebuilds an episode in progress: reset with its seed, then step its actions.

        Args:
            plans: env index → (seed, (n, A) actions); envs not named are left alone.

        Returns:
            The observation after the actions, or None when this env has no plan.

        Raises:
            EnvSpecError: the episode ends during the replay (the env is not deterministic).
        """
        if self.index not in plans:
            return None
        seed, actions = plans[self.index]
        observation, _ = self.reset(seed=seed)
        for action in actions:
            observation, _, terminated, truncated, _ = self.step(action)
            if terminated or truncated:
                raise EnvSpecError("the episode ended while replaying it: env not deterministic")
        return observation

    def _flat(self, observation) -> np.ndarray:
        if self._keys is None:
            return np.asarray(observation, np.float32).reshape(-1)
        return np.concatenate(
            [np.asarray(observation[key], np.float32).reshape(-1) for key in self._keys]
        )


def make_env(
    spec: str, piece: str, options: dict, seed: int, index: int = 0, residual=None
) -> CanonicalEnv:
    """The wrapped environment named by ``spec`` (``piano`` or ``gymnasium:ID``); with a
    ``piano_policy.residual.Residual``, the piano env whose actions correct the expert's.

    Raises:
        EnvSpecError: unknown spec, piece or option, or a residual of another env.
    """
    if spec == PIANO:
        from piano_score.notes import ScoreError
        from piano_sim.env import make_env as make_piano_env
        from piano_sim.errors import PianoSimError

        try:
            env = make_piano_env(piece, seed=seed, **options)
        except (PianoSimError, ScoreError) as error:
            raise EnvSpecError(f"cannot make the piano env for {piece!r}: {error}") from None
    elif spec.startswith(GYMNASIUM_PREFIX):
        try:
            env = gymnasium.make(spec[len(GYMNASIUM_PREFIX) :], **options)
        except (gymnasium.error.Error, TypeError) as error:
            raise EnvSpecError(f"cannot make {spec!r}: {error}") from None
    else:
        raise EnvSpecError(f"unknown env {spec!r}: use '{PIANO}' or '{GYMNASIUM_PREFIX}ID'")
    if residual is None:
        return CanonicalEnv(env, index)
    if spec != PIANO:
        raise EnvSpecError(f"a residual player corrects the piano expert, not a {spec!r} env")
    from piano_policy.residual import ResidualEnv

    return ResidualEnv(env, residual, index)


class EnvBatch:
    """N environments stepped together: the env itself for N = 1, else an AsyncVectorEnv.

    Episodes are reset explicitly (autoreset disabled), each with its own seed.

    Args:
        spec, piece, options, seed, residual: as :func:`make_env`; env i gets seed + i.
        num_envs: N.
    """

    def __init__(
        self, spec: str, piece: str, options: dict, seed: int, num_envs: int, residual=None
    ):
        factories = [
            functools.partial(make_env, spec, piece, options, seed + i, i, residual)
            for i in range(num_envs)
        ]
        self.num_envs = num_envs
        if num_envs == 1:
            self._env = factories[0]()
            self._vector = None
            self.layout = self._env.layout
            self.action_dim = self._env.action_space.shape[0]
        else:
            probe = factories[0]()  # the spaces, and a clear error before workers start
            self.layout = probe.layout
            self.action_dim = probe.action_space.shape[0]
            self._vector = AsyncVectorEnv(
                factories, context="spawn", autoreset_mode=AutoresetMode.DISABLED
            )
            probe.close()

    def step(self, actions: np.ndarray):
        """Steps every env; returns obs (N, D), rewards, terminated and truncated (N,)."""
        if self._vector is None:
            obs, reward, terminated, truncated, _ = self._env.step(actions[0])
            return obs[None], np.array([reward]), np.array([terminated]), np.array([truncated])
        obs, reward, terminated, truncated, _ = self._vector.step(actions)
        return obs, np.asarray(reward, np.float64), terminated, truncated

    def reset(self, seeds: dict[int, int], obs: np.ndarray) -> None:
        """Resets the envs named in ``seeds`` (index → seed), writing their rows of ``obs``."""
        if self._vector is None:
            obs[0] = self._env.reset(seed=seeds[0])[0]
            return
        mask = np.zeros(self.num_envs, bool)
        mask[list(seeds)] = True
        seed_list = [seeds.get(i) for i in range(self.num_envs)]
        new, _ = self._vector.reset(seed=seed_list, options={"reset_mask": mask})
        obs[mask] = new[mask]

    def replay(self, plans: dict) -> dict[int, np.ndarray]:
        """Rebuilds episodes in progress (see :meth:`CanonicalEnv.replay`): index → obs."""
        if self._vector is None:
            return {0: self._env.replay(plans)} if 0 in plans else {}
        results = self._vector.call("replay", plans)
        return {i: obs for i, obs in enumerate(results) if obs is not None}

    def close(self) -> None:
        """Closes the envs (and their worker processes)."""
        (self._env if self._vector is None else self._vector).close()
