"""Hierarchical Actor-Critic (Levy et al., ICLR 2019), two levels, from scratch — the paper's
HAC baseline.

The high level proposes continuous sub-goals in a goal space; the low level has `horizon_low`
primitive steps to reach each. Goal space (`GOAL_SPACE`, 4-D, a projection of the
observation):

    [p_ee − p_target (x, y, z),  lateral distance of the handled obstacle from the target axis]

"handled" is the obstacle nearest the target's axis within the ROI's height band (the one the
env's push option would pick); with none near, the lateral distance reads `CLEAR`.
The task goal is `[0, 0, 0, CLEAR]` within `task_threshold`: the cup at the target and the
obstacle out of the ROI (40–80 mm from the axis). A failed trial (swallowed obstacle, damage,
dropped target) achieves no goal.

What makes it HAC and not just two DDPGs (Levy's Sec. 3, docs/design.md §9):
- hindsight action transitions: the high level's action is replaced by the sub-goal the low
  level actually reached, so the high level learns as if its low level were optimal;
- hindsight goal transitions: every transition of a window (low) or an episode (high) is
  stored again with goals taken from states achieved later, rewards recomputed;
- sub-goal testing: with probability λ = 0.3 the low level runs greedily; a missed tested
  sub-goal gives the high level a penalty −H with no bootstrap;
- critics bounded to [−H, 0] by `−H·sigmoid(·)`, targets clipped to the same range;
- per-dimension thresholds; uniform random actions mixed with Gaussian noise.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any
from dataclasses import asdict, dataclass, field

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.torch_layers import create_mlp
from stable_baselines3.common.utils import polyak_update
from torch import nn
from torch.nn import functional as F

from vgpa_cli.config import TaskConfig
from vgpa_cli.policy.observation import MAX_OBSTACLES, OBS_DIM, OBS_LAYOUT

GOAL_SPACE = ("ee_dx", "ee_dy", "ee_dz", "handled_lateral")
GOAL_DIM = len(GOAL_SPACE)
CLEAR = 0.06
"""Lateral distance (m) read when no obstacle is in the ROI: the middle of 40–80 mm."""


@dataclass(frozen=True)
class HACConfig:
    """Hyper-parameters of the two-level HAC baseline (one object, stored with the run)."""

    horizon_low: int = 20
    """H of the low level: primitive steps to reach one sub-goal."""
    horizon_high: int = 10
    """H of the high level: sub-goals per episode (20 × 10 = the 200-step trial)."""
    subgoal_test_rate: float = 0.3
    """λ: probability that a sub-goal is tested (the low level runs greedily)."""
    subgoal_low: tuple[float, float, float, float] = (-0.08, -0.08, -0.15, 0.0)
    """Lower bounds of a proposed sub-goal, per goal dimension (m)."""
    subgoal_high: tuple[float, float, float, float] = (0.08, 0.08, 0.03, CLEAR)
    """Upper bounds of a proposed sub-goal (m)."""
    subgoal_threshold: tuple[float, float, float, float] = (0.01, 0.01, 0.01, 0.01)
    """Per-dimension tolerance within which the low level has reached its sub-goal (m)."""
    task_threshold: tuple[float, float, float, float] = (0.01, 0.01, 0.01, 0.02)
    """Per-dimension tolerance of the task goal [0, 0, 0, CLEAR] (m): 10 mm of Eq. 9 on each
    axis, the obstacle 40–80 mm from the target's axis."""
    hindsight_goals: int = 3
    """Hindsight goal transitions stored per real transition (Levy's 'future' goals)."""
    gamma: float = 0.98
    """Discount of both levels."""
    random_action_rate: float = 0.2
    """Probability of a uniform random action or sub-goal while exploring."""
    noise_low: float = 0.1
    """Gaussian noise on a low-level action (fraction of its [−1, 1] range)."""
    noise_high: float = 0.1
    """Gaussian noise on a sub-goal (fraction of each dimension's half range)."""
    net_arch: tuple[int, ...] = (64, 64)
    """Hidden layers of every actor and critic."""
    lr: float = 1e-3
    """Adam learning rate (paper's value)."""
    batch_size: int = 256
    """Mini-batch size (paper's value)."""
    buffer_size: int = 200_000
    """Transitions kept per level."""
    gradient_steps: int = 20
    """Gradient steps per level after each episode."""
    tau: float = 0.05
    """Soft target update rate."""
    input_scale: float = 10.0
    """Positions are a few cm; inputs are multiplied by this so the nets see O(1) numbers."""
    extra: dict = field(default_factory=dict)
    """Free-form notes stored with the run (not read by the algorithm)."""


# ---------------------------------------------------------------------------- goal space
def achieved_subgoal(observation: np.ndarray, task: TaskConfig) -> np.ndarray:
    """The goal-space point an observation is at (the projection HAC's goals live in).

    The handled obstacle is the one nearest the target's axis among those within the ROI's
    height band (the one in the rising cup's way, as the env's push option picks it); its
    lateral distance is capped at `CLEAR`, so every obstacle well outside the ROI reads alike.
    """
    o = np.asarray(observation, dtype=np.float32)
    g = np.empty(GOAL_DIM, dtype=np.float32)
    g[:3] = o[OBS_LAYOUT["ee_minus_target"]]
    lateral = CLEAR
    base = OBS_LAYOUT["obstacles_minus_target"].start
    for k in range(MAX_OBSTACLES):
        dx, dy, dz, present = o[base + 4 * k: base + 4 * k + 4]
        if present > 0.5 and -task.roi_below <= dz <= task.roi_above:
            lateral = min(lateral, float(np.hypot(dx, dy)))
    g[3] = lateral
    return g


def task_goal() -> np.ndarray:
    """The harvest as a goal-space point: the cup at the target, the obstacle clear."""
    return np.array([0.0, 0.0, 0.0, CLEAR], dtype=np.float32)


def goal_reached(achieved, goal, threshold) -> np.ndarray:
    """HAC's per-dimension test: |achieved − goal| ≤ threshold on every dimension (batched)."""
    diff = np.abs(np.asarray(achieved, float) - np.asarray(goal, float))
    return np.all(diff <= np.asarray(threshold, float) + 1e-9, axis=-1)


def goal_reward(achieved, goal, threshold) -> np.ndarray:
    """0 if the goal is reached, −1 otherwise (HAC's sparse reward, batched)."""
    return np.where(goal_reached(achieved, goal, threshold), 0.0, -1.0)


# ---------------------------------------------------------------------------- one level
class BoundedCritic(nn.Module):
    """Q(s, a, g) = −H·sigmoid(f(s, a, g)) ∈ [−H, 0]: no sparse −1 reward can sum below −H
    within a horizon of H, and the bound stops the over-estimation Levy reports."""

    def __init__(self, in_dim: int, horizon: int, net_arch: tuple[int, ...]) -> None:
        super().__init__()
        self.horizon = float(horizon)
        self.net = nn.Sequential(*create_mlp(in_dim, 1, list(net_arch)))

    def forward(self, x: th.Tensor) -> th.Tensor:
        return -self.horizon * th.sigmoid(self.net(x))


class Level:
    """Actor, bounded critic, their targets and a replay buffer of (s ⊕ g, a, r, s′ ⊕ g, done).

    The actor's tanh output is mapped onto [low, high] per action dimension.
    """

    def __init__(self, state_dim: int, low: np.ndarray, high: np.ndarray, horizon: int,
                 cfg: HACConfig, scale: float) -> None:
        self.low, self.high = np.asarray(low, np.float32), np.asarray(high, np.float32)
        self.mid, self.half = (self.high + self.low) / 2, (self.high - self.low) / 2
        self.horizon, self.cfg, self.scale = horizon, cfg, scale
        act_dim = len(self.low)
        in_dim = state_dim + GOAL_DIM
        self.actor = nn.Sequential(*create_mlp(in_dim, act_dim, list(cfg.net_arch),
                                               squash_output=True))
        self.critic = BoundedCritic(in_dim + act_dim, horizon, cfg.net_arch)
        self.actor_target = nn.Sequential(*create_mlp(in_dim, act_dim, list(cfg.net_arch),
                                                      squash_output=True))
        self.critic_target = BoundedCritic(in_dim + act_dim, horizon, cfg.net_arch)
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.actor_opt = th.optim.Adam(self.actor.parameters(), lr=cfg.lr)
        self.critic_opt = th.optim.Adam(self.critic.parameters(), lr=cfg.lr)
        box = spaces.Box(-np.inf, np.inf, shape=(in_dim,), dtype=np.float32)
        self.buffer = ReplayBuffer(cfg.buffer_size, box,
                                   spaces.Box(-1.0, 1.0, shape=(act_dim,), dtype=np.float32),
                                   device="cpu", handle_timeout_termination=False)

    # actions are stored normalised to [−1, 1] so the critic sees one scale for every level
    def normalise(self, action: np.ndarray) -> np.ndarray:
        return ((np.asarray(action, np.float32) - self.mid) / self.half).clip(-1, 1)

    def act(self, state: np.ndarray, goal: np.ndarray, noise: float, random_rate: float,
            rng: np.random.Generator) -> np.ndarray:
        """The policy's action for (s, g), with ε-uniform and Gaussian exploration if asked."""
        if random_rate > 0 and rng.random() < random_rate:
            return rng.uniform(self.low, self.high).astype(np.float32)
        with th.no_grad():
            x = th.as_tensor(self._input(state, goal)[None])
            u = self.actor(x)[0].numpy()
        if noise > 0:
            u = u + rng.normal(0.0, noise, size=u.shape)
        return (self.mid + self.half * np.clip(u, -1, 1)).astype(np.float32)

    def store(self, state, action, reward: float, next_state, goal, done: bool) -> None:
        self.buffer.add(self._input(state, goal)[None], self._input(next_state, goal)[None],
                        self.normalise(action)[None], np.array([reward], np.float32),
                        np.array([float(done)], np.float32), [{}])

    def train(self, gradient_steps: int) -> dict[str, float]:
        """DDPG updates with targets clipped to [−H, 0]; returns the last losses."""
        if self.buffer.size() < self.cfg.batch_size:
            return {}
        q_loss = pi_loss = th.zeros(())
        for _ in range(gradient_steps):
            b = self.buffer.sample(self.cfg.batch_size)
            with th.no_grad():
                a2 = self.actor_target(b.next_observations)
                q2 = self.critic_target(th.cat([b.next_observations, a2], 1))
                y = b.rewards + (1 - b.dones) * self.cfg.gamma * q2
                y = y.clamp(-self.horizon, 0.0)
            q = self.critic(th.cat([b.observations, b.actions], 1))
            q_loss = F.mse_loss(q, y)
            self.critic_opt.zero_grad()
            q_loss.backward()
            self.critic_opt.step()
            pi = self.actor(b.observations)
            pi_loss = -self.critic(th.cat([b.observations, pi], 1)).mean()
            self.actor_opt.zero_grad()
            pi_loss.backward()
            self.actor_opt.step()
            polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.cfg.tau)
            polyak_update(self.critic.parameters(), self.critic_target.parameters(),
                          self.cfg.tau)
        return {"critic_loss": q_loss.item(), "actor_loss": pi_loss.item()}

    def state_dict(self) -> dict:
        return {k: getattr(self, k).state_dict() for k in
                ("actor", "critic", "actor_target", "critic_target", "actor_opt", "critic_opt")}

    def load_state_dict(self, d: dict) -> None:
        for k, v in d.items():
            getattr(self, k).load_state_dict(v)

    def _input(self, state, goal) -> np.ndarray:
        return (np.concatenate([state, goal]).astype(np.float32) * self.scale)


def make_levels(cfg: HACConfig) -> tuple[Level, Level]:
    """(low, high): the low level acts in the env's [−1, 1]⁵, the high level in sub-goals."""
    low = Level(OBS_DIM, -np.ones(5), np.ones(5), cfg.horizon_low, cfg, cfg.input_scale)
    high = Level(OBS_DIM, np.asarray(cfg.subgoal_low), np.asarray(cfg.subgoal_high),
                 cfg.horizon_high, cfg, cfg.input_scale)
    return low, high


def hindsight_goal_indices(n: int, t: int, k: int, rng: np.random.Generator) -> list[int]:
    """Indices of up to k states achieved at or after step t of an n-step window: always the
    last one (Levy relabels the whole window with its final state), the rest drawn from the
    future."""
    if n <= 0 or t >= n:
        return []
    picks = [n - 1]
    if k > 1:
        picks += [int(i) for i in rng.integers(t, n, size=k - 1)]
    return picks


def horizon_for(max_steps: int, horizon_low: int) -> int:
    """Sub-goals needed so that H_high × H_low covers a trial of `max_steps` steps."""
    return int(math.ceil(max_steps / horizon_low))


# ---------------------------------------------------------------------------- the agent
@dataclass
class HACEpisode:
    """What one episode did: the harvest outcome and how the sub-goals fared."""

    scenario_id: str
    level: str
    success: bool
    failure_reason: str | None
    steps: int
    subgoals: int
    subgoals_reached: int
    tested: int = 0
    test_penalties: int = 0


@dataclass
class _Step:
    s: np.ndarray
    a: np.ndarray
    s2: np.ndarray
    ag2: np.ndarray
    failed: bool


class HACAgent:
    """Two HAC levels acting on `vgpa/StrawberryHarvest-v0` (run_episode is Levy's Alg. 1)."""

    def __init__(self, cfg: HACConfig, task: TaskConfig, seed: int = 0) -> None:
        self.cfg, self.task = cfg, task
        self.low, self.high = make_levels(cfg)
        self.rng = np.random.default_rng(seed)
        self.goal = task_goal()

    def run_episode(self, env, reset_options: dict | None = None, train: bool = True,
                    seed: int | None = None) -> HACEpisode:
        """One trial. With `train`, explore, test sub-goals (λ) and store every transition
        (real, hindsight action, hindsight goal, test penalty); without, act greedily."""
        cfg, rng = self.cfg, self.rng
        obs, info = env.reset(seed=seed, options=reset_options)
        s = obs["observation"]
        high_steps: list[_Step] = []
        reached_count = tested = penalties = steps = 0
        ended = False
        info = {"harvest_success": False, "failure_reason": None}
        for _ in range(cfg.horizon_high):
            subgoal = self.high.act(s, self.goal, cfg.noise_high if train else 0.0,
                                    cfg.random_action_rate if train else 0.0, rng)
            testing = train and rng.random() < cfg.subgoal_test_rate
            explore_low = train and not testing
            window: list[_Step] = []
            reached = False
            s_start = s
            for _ in range(cfg.horizon_low):
                a = self.low.act(s, subgoal, cfg.noise_low if explore_low else 0.0,
                                 cfg.random_action_rate if explore_low else 0.0, rng)
                obs, _, term, trunc, info = env.step(a)
                s2 = obs["observation"]
                step = _Step(s, a, s2, achieved_subgoal(s2, self.task),
                             bool(term and not info["harvest_success"]))
                window.append(step)
                s, steps = s2, steps + 1
                reached = bool(goal_reached(step.ag2, subgoal, cfg.subgoal_threshold)
                               and not step.failed)
                ended = bool(term or trunc)
                if ended or reached:
                    break
            reached_count += int(reached)
            tested += int(testing)
            end = window[-1]
            # hindsight action: the high level "asked for" what the low level reached
            hindsight_action = subgoal if reached else end.ag2
            high_steps.append(_Step(s_start, hindsight_action, end.s2, end.ag2, end.failed))
            if train:
                self._store_window(window, subgoal)
                if testing and not reached:
                    penalties += 1
                    self.high.store(s_start, subgoal, -float(cfg.horizon_high), end.s2,
                                    self.goal, True)
            if ended:
                break
        if train:
            self._store_high(high_steps)
            self.low.train(cfg.gradient_steps)
            self.high.train(cfg.gradient_steps)
        scen = env.unwrapped.scenario
        return HACEpisode(scenario_id=scen.id, level=scen.level,
                          success=bool(info["harvest_success"]),
                          failure_reason=info.get("failure_reason"), steps=steps,
                          subgoals=len(high_steps), subgoals_reached=reached_count,
                          tested=tested, test_penalties=penalties)

    # the low level's window is its own HER episode: relabel with states achieved in it
    def _store_window(self, window: list[_Step], subgoal: np.ndarray) -> None:
        self._store_relabelled(self.low, window, subgoal, self.cfg.subgoal_threshold)

    def _store_high(self, high_steps: list[_Step]) -> None:
        self._store_relabelled(self.high, high_steps, self.goal, self.cfg.task_threshold)

    def _store_relabelled(self, level: Level, traj: list[_Step], goal: np.ndarray,
                          threshold) -> None:
        """The real transitions under `goal`, then each again under hindsight goals drawn
        from the states the trajectory achieved later. A failed trial's last transition
        reaches no goal and ends without bootstrap."""
        n = len(traj)
        for t, st in enumerate(traj):
            goals = [goal] + [traj[i].ag2 for i in
                              hindsight_goal_indices(n, t, self.cfg.hindsight_goals, self.rng)]
            for g in goals:
                hit = bool(goal_reached(st.ag2, g, threshold)) and not st.failed
                level.store(st.s, st.a, 0.0 if hit else -1.0, st.s2, g, hit or st.failed)

    def act_greedy(self, observation: np.ndarray, subgoal: np.ndarray) -> np.ndarray:
        return self.low.act(observation, subgoal, 0.0, 0.0, self.rng)

    def propose(self, observation: np.ndarray) -> np.ndarray:
        return self.high.act(observation, self.goal, 0.0, 0.0, self.rng)

    def state_dict(self) -> dict:
        """Nets, optimisers, the exploration generator and the config (so a checkpoint alone
        rebuilds the agent for evaluation)."""
        return {"low": self.low.state_dict(), "high": self.high.state_dict(),
                "rng": self.rng.bit_generator.state, "config": asdict(self.cfg)}

    @classmethod
    def from_state_dict(cls, d: dict, task: TaskConfig) -> HACAgent:
        cfg = HACConfig(**{k: tuple(v) if isinstance(v, list) else v
                           for k, v in d["config"].items()})
        agent = cls(cfg, task)
        agent.load_state_dict(d)
        return agent

    def load_state_dict(self, d: dict) -> None:
        self.low.load_state_dict(d["low"])
        self.high.load_state_dict(d["high"])
        self.rng.bit_generator.state = d["rng"]

    def buffers(self) -> dict[str, ReplayBuffer]:
        return {"low": self.low.buffer, "high": self.high.buffer}


class HACController:
    """Greedy HAC in the evaluation protocol: a new sub-goal every H steps or when reached."""

    name = "hac"

    def __init__(self, agent: HACAgent) -> None:
        self.agent = agent
        self.subgoal: np.ndarray | None = None
        self.left = 0

    def begin_trial(self, env) -> None:
        self.subgoal, self.left = None, 0

    def act(self, env, obs) -> np.ndarray:
        s = obs["observation"]
        if self.subgoal is not None and goal_reached(
                achieved_subgoal(s, self.agent.task), self.subgoal,
                self.agent.cfg.subgoal_threshold):
            self.left = 0
        if self.subgoal is None or self.left <= 0:
            self.subgoal, self.left = self.agent.propose(s), self.agent.cfg.horizon_low
        self.left -= 1
        return self.agent.act_greedy(s, self.subgoal)


def load_hac_controller(record: Any) -> HACController:
    """The greedy HAC of a run's last checkpoint (`vgpa eval --run RUN_ID`), with the task
    of the world it trained in (its goal space reads the ROI's height band)."""
    from vgpa_cli.config import WorldConfig
    from vgpa_cli.errors import VgpaError

    path = Path(record.run_dir) / "checkpoint" / "hac.pt"
    if not path.is_file():
        raise VgpaError(f"run {record.id} has no checkpoint at {path} (no epoch finished)")
    d = th.load(path, weights_only=False)
    task = WorldConfig.from_dict(getattr(record, "world_config", None)).task
    return HACController(HACAgent.from_state_dict(d, task))
