import numpy as np
import pytest
import torch

from lcgym.core.task import get_task
from lcgym.data import load_episodes
from lcgym.data.collection import use_datasets_root
from lcgym_algos.data import Normalizer, TransitionData, load_task_data


def test_tensors_line_up_with_the_episodes(tiny_data):
    expert, general = tiny_data
    assert len(expert) == int(expert.is_expert.sum()) > 0
    assert int(general.is_expert.sum()) == len(expert)
    assert general.obs.shape == (len(general), 9) and general.action.shape == (len(general), 4)
    assert general.codes.shape == (len(general), 6) and general.codes.min() >= 0
    assert len(general.labels) == len(general) and all(general.labels)
    # next_obs of a transition is obs of the next one within an episode
    same = general.episode[1:] == general.episode[:-1]
    torch.testing.assert_close(general.next_obs[:-1][same], general.obs[1:][same])


def test_normalizer_round_trip(tiny_data):
    _, general = tiny_data
    normalizer = Normalizer.fit(general)
    z = normalizer.obs(general.obs)
    assert torch.allclose(z.mean(0), torch.zeros(9), atol=1e-4)
    a = normalizer.action(general.action)
    assert a.min() >= -1 - 1e-5 and a.max() <= 1 + 1e-5
    torch.testing.assert_close(normalizer.unaction(a), general.action, atol=1e-5, rtol=1e-5)


def test_clear_errors(tiny_root, tiny_data):
    with pytest.raises(FileNotFoundError, match="lcgym build sweep"):
        load_task_data("sweep", "general", tiny_root)
    expert, _ = tiny_data
    bad = TransitionData(**{**expert.__dict__, "obs": expert.obs.clone()})
    bad.obs[3, 1] = float("nan")
    with pytest.raises(ValueError, match="NaN or inf in 'obs' at transition 3"):
        bad.check_finite()


def test_other_task_data_is_rejected(tiny_root):
    with use_datasets_root(tiny_root):
        eps = load_episodes(get_task("boxclose").dataset_id("expert"))
    for ep in eps:
        ep.observations = np.concatenate([ep.observations, ep.observations[:, :1]], axis=1)
    with pytest.raises(ValueError, match="10 dims but task 'sweep' has 9"):
        TransitionData.from_episodes("sweep", eps)


def test_a_pseudo_expert_partition_loads_as_task_data(tiny_root, tmp_path):
    from lcgym.data import pseudo_expert_dataset

    root = tmp_path / "minari"
    (root / "lcgym" / "boxclose").mkdir(parents=True)
    source = get_task("boxclose").dataset_id("general")
    (root / source).symlink_to(tiny_root / source)
    target, block = pseudo_expert_dataset(source, 3, root=root)
    data = load_task_data("boxclose", root=root, dataset_id=target)
    assert len(data) == block["partition"]["kept_steps"] > 0
    assert data.episode.unique().numel() == block["partition"]["runs"]
    assert bool((data.codes[:, 1] == 1).all())  # every step's <A> is good
