"""Wrapper behaviour beyond the shared task suite (tests/tasks/test_shared_suite.py)."""

import gymnasium as gym
import numpy as np
import pytest

from lcgym.core.wrapper import make_labelled_env


def rollout(env_id, seed, steps=6, **kwargs):
    env = gym.make(env_id, **kwargs)
    obs, info = env.reset(seed=seed)
    trace = [(obs, info)]
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(info["expert_action"])
        trace.append((obs, info))
        if terminated or truncated:
            break
    env.close()
    return trace


def test_step_before_reset_is_an_error():
    env = make_labelled_env("boxclose")
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros(4))


def test_components_subset_and_callbacks():
    seen = []
    trace = rollout(
        "lcgym/BoxClose-v0",
        seed=0,
        components="A",
        callbacks=[lambda critique, info: seen.append(critique)],
    )
    for _, info in trace[1:]:
        assert info["critique"].startswith("The action is")
        assert "lid" not in info["critique"]
    assert len(seen) == len(trace) - 1
    assert seen[0].text == trace[1][1]["critique"]


def test_language_stream_is_independent_of_the_simulator():
    plain = rollout("lcgym/Sweep-v0", seed=5)
    verbose = rollout("lcgym/Sweep-v0", seed=5, verbose=True)
    for (obs_a, info_a), (obs_b, info_b) in zip(plain, verbose, strict=True):
        np.testing.assert_array_equal(obs_a, obs_b)
        np.testing.assert_array_equal(info_a["critique_codes"], info_b["critique_codes"])
    assert plain[1][1]["critique"] != verbose[1][1]["critique"]


def test_rendering_works_headless_by_default_and_exits_cleanly():
    import os
    import subprocess
    import sys

    script = (
        "import gymnasium as gym, lcgym, os\n"
        "from gymnasium.utils.env_checker import check_env\n"
        "assert os.environ['MUJOCO_GL'] == 'egl'\n"
        "for name in ('Sweep', 'BoxClose'):\n"
        "    env = gym.make(f'lcgym/{name}-v0', render_mode='rgb_array')\n"
        "    env.reset(seed=0)\n"
        "    frame = env.render()\n"
        "    assert frame.shape == (480, 480, 3) and frame.std() > 0\n"
        "    check_env(env)\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY")}
    done = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert "Exception ignored" not in done.stderr and "EGLError" not in done.stderr
