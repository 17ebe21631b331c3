"""PegInsert: the CPU render shim, the PPO expert in numpy and the label rules (label-rules §6)."""

import dataclasses
import json
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from lcgym.core.critique import Guidance
from lcgym.core.task import Transition
from lcgym.data.collection import EVAL_SEED_OFFSET
from lcgym.utils import MissingCheckpointError, RenderDeviceError
from tests.tasks.rollouts import expert_episode

pytest.importorskip("mani_skill")

from lcgym.tasks import _maniskill_compat as compat
from lcgym.tasks.peginsert import (
    CHECKPOINT,
    JOINT_DELTA,
    PEGINSERT_SCHEMA,
    TRANSLATION_DEAD_BAND,
    PegInsertLabeler,
    PegInsertTaskEnv,
    PpoExpert,
    StrictPegInsertLabeler,
    commanded_poses,
    features,
    quat_to_matrix,
    tcp_pose,
)

ROOT = Path(__file__).resolve().parents[2]
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
EPISODE_SEED = EVAL_SEED_OFFSET + 11
"""A held-out seed whose mean-action episode succeeds and whose stage went back under the v0
rules (docs/labels.md)."""


def test_the_shim_replaces_the_render_classes_only_without_a_device(monkeypatch):
    import sapien.render

    assert compat.neutralise_rendering() in (True, False)
    if compat.neutralise_rendering():  # no device here: every loaded binding is inert
        material = sapien.render.RenderMaterial(base_color=[1, 0, 0, 1])
        assert material.base_color is None and not compat.has_render_device()
        assert isinstance(material, sapien.render.RenderMaterial)


def test_a_missing_render_device_is_detected_and_other_errors_are_not_swallowed(monkeypatch):
    import sapien.render

    def fails(message):
        def construct(*args, **kwargs):
            raise RuntimeError(message)

        return construct

    monkeypatch.setattr(sapien.render, "RenderMaterial", fails(compat.NO_DEVICE))
    assert not compat.has_render_device()
    monkeypatch.setattr(sapien.render, "RenderMaterial", fails("out of memory"))
    with pytest.raises(RuntimeError, match="out of memory"):
        compat.has_render_device()


def test_rendering_without_a_device_is_one_clear_error(monkeypatch):
    from lcgym.tasks import peginsert

    monkeypatch.setattr(peginsert, "has_render_device", lambda: False)
    with pytest.raises(RenderDeviceError, match="no Vulkan device"):
        PegInsertTaskEnv(render_mode="rgb_array")
    with pytest.raises(ValueError, match="only 'rgb_array'"):
        PegInsertTaskEnv(render_mode="human")


def test_it_renders_frames_where_sapien_has_a_device():
    compat.neutralise_rendering()
    if not compat.has_render_device():
        pytest.skip("SAPIEN has no Vulkan device here (Mesa >= 24.3 lavapipe: make render-deps)")
    env = PegInsertTaskEnv(render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    env.step(np.full(8, 0.5, dtype=np.float32))
    second = env.render()
    env.close()
    assert first.shape == (512, 512, 3) and first.dtype == np.uint8 and first.std() > 10
    assert np.abs(first.astype(int) - second).sum() > 0  # the arm moved


def test_the_shim_fails_loudly_when_sapien_renames_its_classes(monkeypatch):
    fake = types.ModuleType("sapien.render")
    fake.RenderMaterial = object
    monkeypatch.setitem(sys.modules, "sapien.render", fake)
    monkeypatch.setattr(sys.modules["sapien"], "render", fake)
    with pytest.raises(compat.SapienLayoutError, match="RenderTexture2D"):
        compat.neutralise_rendering()


def test_the_committed_expert_is_the_ppo_actor_with_its_provenance():
    expert = PpoExpert()
    assert [w.shape for w, _ in expert.layers] == [(256, 43), (256, 256), (256, 256), (8, 256)]
    assert expert.metadata["license"] == "MIT" and len(expert.metadata["sha256"]) == 64
    assert expert.metadata["source"].endswith("CHYang25/LLF-Bench")
    obs = np.random.default_rng(0).normal(size=(43,))
    hidden = obs
    for i, (w, b) in enumerate(expert.layers):
        hidden = hidden @ w.T + b
        hidden = np.tanh(hidden) if i < 3 else hidden
    np.testing.assert_allclose(expert.act(obs), np.clip(hidden, -1, 1), atol=1e-6)
    a, b = (expert.act(obs, np.random.default_rng(7)) for _ in range(2))
    np.testing.assert_array_equal(a, b)  # seeded draws
    assert not np.allclose(a, expert.act(obs)) and np.all(np.abs(a) <= 1)
    assert json.loads(json.dumps(expert.metadata)) == expert.metadata


def test_a_missing_checkpoint_names_the_conversion_script(tmp_path):
    with pytest.raises(MissingCheckpointError, match=r"convert_maniskill_ppo\.py"):
        PpoExpert(checkpoint=tmp_path / "nope.npz")
    assert CHECKPOINT.exists()


def test_the_conversion_script_reproduces_the_npz_and_refuses_other_files(tmp_path):
    import torch

    expert = PpoExpert()
    state = {
        f"actor_mean.{2 * i}.weight": torch.tensor(w) for i, (w, _) in enumerate(expert.layers)
    }
    state |= {f"actor_mean.{2 * i}.bias": torch.tensor(b) for i, (_, b) in enumerate(expert.layers)}
    state["actor_logstd"] = torch.tensor(np.log(expert.std)[None])
    torch.save(state, tmp_path / "ckpt.pt")
    script = [sys.executable, str(ROOT / "scripts" / "convert_maniskill_ppo.py")]
    subprocess.run([*script, str(tmp_path / "ckpt.pt"), str(tmp_path / "out.npz")], check=True)
    back = PpoExpert(checkpoint=tmp_path / "out.npz")
    for (w, b), (w2, b2) in zip(expert.layers, back.layers, strict=True):
        np.testing.assert_array_equal(w, w2)
        np.testing.assert_array_equal(b, b2)
    (tmp_path / "junk.pt").write_text("not a checkpoint")
    done = subprocess.run(
        [*script, str(tmp_path / "junk.pt"), str(tmp_path / "x.npz")],
        capture_output=True,
        text=True,
    )
    error = done.stderr.strip().splitlines()[-1]  # argparse's usage line, then one error line
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert error.startswith("convert_maniskill_ppo.py: error:") and "not a ppo_fast" in error


def test_the_env_speaks_numpy_and_a_reset_seed_fixes_the_episode():
    env = PegInsertTaskEnv()
    first, _ = env.reset(seed=4)
    assert first.shape == (43,) and first.dtype == np.float64
    obs, reward, _, truncated, info = env.step(np.zeros(8, dtype=np.float32))
    assert obs.shape == (43,) and isinstance(reward, float) and not truncated
    assert set(info) == {"success", "peg_grasped"}
    env.reset(seed=5)
    again, _ = env.reset(seed=4)
    np.testing.assert_array_equal(first, again)
    with pytest.raises(ValueError, match=r"shape \(8,\)"):
        env.step(np.zeros(7))
    env.close()


def peg_obs(tcp=(0.0, 0.0, 0.02), peg=(0.0, 0.0, 0.02), hole=(0.3, 0.2, 0.1), q_peg=IDENTITY):
    obs = np.zeros(43)
    obs[18:21], obs[21:25] = tcp, IDENTITY
    obs[25:28], obs[28:32] = peg, q_peg
    obs[32:35] = (0.1, 0.02, 0.02)
    obs[35:38], obs[38:42], obs[42] = hole, IDENTITY, 0.025
    return obs


def transition(obs, next_obs, grip=1.0, grasped=False, success=False, expert=None):
    action = np.full(8, 0.5)
    action[-1] = grip
    expert = np.full(8, -0.5, dtype=np.float32) if expert is None else expert
    info = {"success": success, "peg_grasped": grasped}
    return Transition(obs, action, next_obs, expert, expert, info)


def test_features_measure_the_peg_against_the_hole():
    turned = np.array([np.cos(0.1), 0.0, 0.0, np.sin(0.1)])  # 0.2 rad about z
    f = features(peg_obs(q_peg=turned))
    assert f["L"] == pytest.approx(np.linalg.norm([0.1, 0.02, 0.02]))
    np.testing.assert_allclose(f["v_hp"], [-0.3, -0.2, -0.08])
    assert f["theta"] == pytest.approx(0.2) and f["rho"] == pytest.approx([0.0, 0.0, -0.2])


def test_stages_follow_reach_grip_and_the_hole():
    labeler = PegInsertLabeler()
    far = peg_obs(tcp=(0.3, 0.0, 0.02))
    assert labeler.stage(transition(far, far)) == 0
    near = peg_obs()
    assert labeler.stage(transition(near, near)) == 1  # reached without the peg moving
    assert labeler.stage(transition(near, near, grip=-1.0)) == 1  # closing, no contact yet
    assert labeler.stage(transition(near, near, grip=-1.0, grasped=True)) == 4  # aligned, far
    at_hole = peg_obs(tcp=(0.2, 0.2, 0.1), peg=(0.2, 0.2, 0.1))
    assert labeler.stage(transition(at_hole, at_hole, grip=-1.0, grasped=True)) == 6
    assert labeler.stage(transition(near, near, grip=-1.0, grasped=True, success=True)) == 6


def test_forward_kinematics_reproduce_maniskill_s_tcp_and_joint_delta_controller():
    env = PegInsertTaskEnv()
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(5):
        pose = tcp_pose(obs[:7])
        np.testing.assert_allclose(pose[:3, 3], obs[18:21], atol=1e-5)
        np.testing.assert_allclose(pose[:3, :3], quat_to_matrix(obs[21:25]), atol=1e-5)
        obs, *_ = env.step(rng.uniform(-1, 1, 8).astype(np.float32))
    arm = env.scene.agent.controller.controllers["arm"].config
    assert (arm.lower, arm.upper) == (-JOINT_DELTA, JOINT_DELTA)
    assert arm.use_delta and not arm.use_target  # the target is qpos + delta
    env.close()


def test_guidance_names_the_axes_where_the_step_left_the_expert_s_commanded_move():
    env = PegInsertTaskEnv()
    obs, _ = env.reset(seed=3)
    expert = np.zeros(8, dtype=np.float32)
    expert[1] = 1.0  # the shoulder: a move of centimetres
    move = commanded_poses(obs, expert)[0][:3, 3] - obs[18:21]
    moved, *_ = env.step(expert)
    env.close()
    big = np.abs(move) >= TRANSLATION_DEAD_BAND
    assert big.any() and np.all(np.sign(moved[18:21] - obs[18:21])[big] == np.sign(move)[big])

    def items(before: np.ndarray) -> dict[str, int]:
        t = transition(before, obs, expert=expert)
        critique = PegInsertLabeler().label(t)
        assert critique.stage == 0  # reaching: the tcp's items
        return {g.slot: g.value for g in critique.guidance}

    away, toward = obs.copy(), obs.copy()
    away[18:21] += 0.01 * np.sign(move)  # the step went 1 cm against the command per axis
    toward[18:21] -= 0.01 * np.sign(move)
    expected = {a: 1 if m > 0 else 2 for a, m, b in zip("xyz", move, big, strict=True) if b}
    assert items(away) == expected and items(toward) == {}


def test_stage_hysteresis_holds_a_wobbling_peg_at_the_hole_and_aligned():
    def at(theta, distance=0.15, grasped=True):
        peg = (0.3 - distance, 0.2, 0.1)
        turned = np.array([np.cos(theta / 2), 0.0, 0.0, np.sin(theta / 2)])
        obs = peg_obs(tcp=peg, peg=peg, q_peg=turned)
        return transition(obs, obs, grip=-1.0, grasped=grasped)

    labeler = PegInsertLabeler()
    stages = [labeler.label(at(theta)).stage for theta in (0.05, 0.12, 0.2, 0.12, 0.05)]
    assert stages == [5, 5, 3, 3, 5]  # enters below 0.1 rad, leaves at ALIGN_EXIT = 0.15
    assert PegInsertLabeler().stage(at(0.12)) == 3
    wide = 2.1 * features(at(0.0).obs)["L"]  # between 2L (arrive) and HOLE_EXIT · L (leave)
    assert labeler.label(at(0.05, wide)).stage == 5
    assert PegInsertLabeler().stage(at(0.05, wide)) == 4
    assert labeler.label(at(0.05, grasped=False)).stage == 5  # the contact test flickered
    assert PegInsertLabeler().stage(at(0.05, grasped=False)) == 1


def test_an_action_close_to_the_expert_s_is_good_whatever_the_progress():
    labeler = PegInsertLabeler()
    before, after = peg_obs(tcp=(0.3, 0.0, 0.02)), peg_obs(tcp=(0.4, 0.0, 0.02))
    expert = np.full(8, 0.5, dtype=np.float32)
    expert[-1] = 1.0
    near, far = expert + 0.04, expert + 0.06  # RMS 0.04 and 0.06 from π_E(s_t)
    near_t, far_t = transition(before, after, expert=expert), transition(before, after)
    assert labeler.optimal(dataclasses.replace(near_t, action=near))
    assert not labeler.optimal(dataclasses.replace(far_t, action=far, expert_action=expert))


def test_strict_rule_follows_the_expert_s_joint_move_and_keeps_the_progress_tests():
    strict = StrictPegInsertLabeler()
    before, closer = peg_obs(tcp=(0.3, 0.0, 0.02)), peg_obs(tcp=(0.25, 0.0, 0.02))
    expert = np.zeros(8, dtype=np.float32)
    expert[:2], expert[-1] = (0.6, 0.8), 1.0  # a joint move of length 1, gripper open
    across = expert + np.array([0.8, -0.6, 0, 0, 0, 0, 0, 0], dtype=np.float32)  # ⟂ the move
    reach = transition(before, closer, expert=expert)
    assert strict.optimal(dataclasses.replace(reach, action=across))  # RMS 0.35, on the move
    for bad in (expert * np.float32(1.2), -expert):  # overshoot by 0.2, reversed
        bad[-1] = 1.0
        assert not strict.optimal(dataclasses.replace(reach, action=bad))
    shut = across.copy()
    shut[-1] = -0.1
    assert not strict.optimal(dataclasses.replace(reach, action=shut))  # closes, expert opens
    away = transition(before, peg_obs(tcp=(0.35, 0.0, 0.02)), expert=expert)
    assert not strict.optimal(dataclasses.replace(away, action=across))  # no progress
    assert strict.optimal(dataclasses.replace(away, action=expert.copy()))  # the expert's own
    assert PegInsertLabeler().optimal(dataclasses.replace(away, action=expert + 0.04))
    assert not strict.optimal(dataclasses.replace(away, action=expert + 0.04))


def test_the_mean_expert_s_episode_is_all_good_and_its_stages_never_go_back():
    codes, success = expert_episode("lcgym/PegInsert-v0", EPISODE_SEED)
    progress = np.array([s.progress for s in PEGINSERT_SCHEMA.stages])[codes[:, 0]]
    assert success and codes[-1, 0] == 6 and np.all(codes[:, 1] == 1)
    assert np.all(np.diff(progress) >= 0)


def test_the_expert_s_own_action_is_good_and_the_last_stage_has_no_reason():
    labeler = PegInsertLabeler()
    before = peg_obs(tcp=(0.3, 0.0, 0.02))
    after = peg_obs(tcp=(0.4, 0.0, 0.02))
    assert not labeler.label(transition(before, after)).optimal
    expert = np.full(8, 0.5, dtype=np.float32)
    expert[-1] = 1.0
    assert labeler.label(transition(before, after, expert=expert)).optimal
    done = PEGINSERT_SCHEMA.critique(6, True).with_text(np.random.default_rng(0))
    assert done.text.startswith("You have") and "since ." not in done.text
    assert all(j not in done.text for j in PEGINSERT_SCHEMA.reason_joiners)


def test_labels_with_reasons_and_rotations_parse_back_to_their_codes():
    rng = np.random.default_rng(0)
    for _ in range(200):
        stage, optimal = int(rng.integers(7)), bool(rng.integers(2))
        slots = [s for s in ("gripper", "x", "z", "roll", "pitch", "yaw") if rng.random() < 0.5]
        items = [
            Guidance(s, 1 if s == "gripper" else int(rng.integers(1, 3)), rng.random() / 20)
            for s in slots
        ]
        critique = PEGINSERT_SCHEMA.critique(stage, optimal, items)
        text = critique.with_text(rng).text
        np.testing.assert_array_equal(PEGINSERT_SCHEMA.parse(text), critique.codes, err_msg=text)
