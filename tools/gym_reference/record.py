"""Known values of gymnasium's own Swimmer-v5 and Ant-v5 on MuJoCo 2.2.2.

Runs gymnasium's environment classes unchanged through the `mujoco` shim of this folder
(`PYTHONPATH=tools/gym_reference:tools/gym_reference/stubs`) and prints, for each rollout,
the numbers graphop-sim's known-value tests assert (Python's `repr`, which round-trips a
float64 exactly):

- start `qpos0`: `reset_noise_scale=0`, i.e. exactly `init_qpos` with zero velocity;
- start `seed0`: gymnasium's own noisy reset with `reset(seed=0)`; its initial qpos and qvel
  are printed so that the Rust side can start from the same state.

Actions: the splitmix64 stream of the design facts (seed 0, row-major (step, actuator),
`a = 2u - 1` with `u = (z >> 11) 2^-53`), float64, for 1000 steps. Ant runs with
`terminate_when_unhealthy=False` so that all 1000 steps are taken; the healthy steps are
counted. Sums are sequential, in step order.
"""

import sys

import gymnasium as gym
import numpy as np

MASK = (1 << 64) - 1


class SplitMix64:
    def __init__(self, seed):
        self.state = seed

    def next_action(self):
        self.state = (self.state + 0x9E3779B97F4A7C15) & MASK
        z = self.state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
        z ^= z >> 31
        return 2.0 * ((z >> 11) * 2.0**-53) - 1.0


def rollout(env_id, start, steps=1000):
    kwargs = {"terminate_when_unhealthy": False} if env_id.startswith("Ant") else {}
    if start == "qpos0":
        kwargs["reset_noise_scale"] = 0.0
    env = gym.make(env_id, **kwargs)
    obs, _ = env.reset(seed=0)
    unwrapped = env.unwrapped
    q_init = unwrapped.data.qpos.copy()
    v_init = unwrapped.data.qvel.copy()
    actions = SplitMix64(0)
    rewards, healthy, truncated = [], 0, False
    for _ in range(steps):
        a = np.array([actions.next_action() for _ in range(unwrapped.model.nu)])
        obs, reward, terminated, truncated, info = env.step(a)
        assert not terminated
        rewards.append(float(reward))
        healthy += int(info.get("reward_survive", 1.0) == 1.0)
    total = 0.0
    for r in rewards:
        total += r
    obs_sum = 0.0
    for o in obs:
        obs_sum += float(o)
    return {
        "q_init": q_init,
        "v_init": v_init,
        "reward0": rewards[0],
        "reward_last": rewards[-1],
        "sum": total,
        "qpos": unwrapped.data.qpos.copy(),
        "qvel": unwrapped.data.qvel.copy(),
        "obs_len": len(obs),
        "obs_sum": obs_sum,
        "obs_tail": obs[-6:].copy(),
        "healthy": healthy,
        "truncated": truncated,
        "last_info": {k: float(v) for k, v in info.items()},
    }


def floats(values):
    return "[" + ", ".join(repr(float(v)) for v in values) + "]"


def main():
    for env_id in sys.argv[1:] or ["Swimmer-v5", "Ant-v5"]:
        for start in ["qpos0", "seed0"]:
            r = rollout(env_id, start)
            print(f"== {env_id} start {start}")
            if start == "seed0":
                print("q_init", floats(r["q_init"]))
                print("v_init", floats(r["v_init"]))
            for key in ["reward0", "reward_last", "sum", "obs_len", "obs_sum", "healthy",
                        "truncated"]:
                print(key, repr(r[key]))
            for key in ["qpos", "qvel", "obs_tail"]:
                print(key, floats(r[key]))
            print("last_info", r["last_info"])


if __name__ == "__main__":
    main()
