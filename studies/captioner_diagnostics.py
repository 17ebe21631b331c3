"""Why does (or doesn't) LC-BC beat BC? Measurements of the captioner μ_φ itself.

    python studies/captioner_diagnostics.py --task boxclose --root data/minari --protocol cpu

1. held-out NLL: ℓ_CE on a 10% episode split of D_G vs the 90% it was trained on;
2. reproduction: how often ``generate(s, a)`` has the true <T>, <A> and <M> (parsed back to codes);
3. discriminativeness: ℓ_CE of the expert label as the expert action is perturbed
   (a_E + σ ε in normalized action units) — it must rise with σ for L_LC to carry signal.
The captioner is trained with the protocol's LC-BC critic settings. Prints Markdown.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

import lcgym
from lcgym_algos import load_task_data, make_config
from lcgym_algos.bench.runner import load_protocol
from lcgym_algos.critics import make_critic
from lcgym_algos.critics.base import take
from lcgym_algos.data import Normalizer


def mean_nll(critic, normalizer, data, index: torch.Tensor, targets) -> float:
    losses = []
    with torch.no_grad():
        for chunk in index.split(256):
            obs = normalizer.obs(data.obs[chunk])
            action = normalizer.action(data.action[chunk])
            losses.append(critic.loss(obs, action, take(targets, chunk, torch.device("cpu"))))
    return float(torch.cat(losses).mean())


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--task", default="boxclose")
    parser.add_argument("--root", default="data/minari")
    parser.add_argument("--protocol", default="cpu")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--samples", type=int, default=2000)
    parser.add_argument("--generate", type=int, default=300)
    args = parser.parse_args()
    torch.set_num_threads(1)
    task = lcgym.get_task(args.task)
    general = load_task_data(task, "general", args.root)
    generator = torch.Generator().manual_seed(args.seed)
    episodes = general.episode.unique()
    held = episodes[torch.randperm(len(episodes), generator=generator)[: len(episodes) // 10]]
    held_mask = torch.isin(general.episode, held)
    train, test = general.subset(~held_mask), general.subset(held_mask)
    overrides = load_protocol(args.protocol).overrides("lc-bc")
    config = make_config("lc-bc", task=task.name, **overrides).critic
    normalizer = Normalizer.fit(general)
    critic = make_critic(config, task.name, train.labels, generator)
    critic.fit(train, normalizer, generator, progress=False)

    pick = torch.Generator().manual_seed(1)
    rows = ["| split | transitions | mean ℓ_CE |", "|---|---:|---:|"]
    for name, data in (("train (90% of D_G episodes)", train), ("held out (10%)", test)):
        index = torch.randperm(len(data), generator=pick)[: args.samples]
        nll = mean_nll(critic, normalizer, data, index, critic.targets(data))
        rows.append(f"| {name} | {len(index)} | {nll:.3f} |")
    print(f"## {task.title} captioner (`{config.backbone}`, protocol {args.protocol})\n")
    print("### Held-out NLL\n")
    print("\n".join(rows))

    index = torch.randperm(len(test), generator=pick)[: args.generate]
    texts = critic.generate(normalizer.obs(test.obs[index]), normalizer.action(test.action[index]))
    parsed = np.stack([task.schema.parse(t) for t in texts])
    truth = test.codes[index].numpy()
    rows = [
        "| component | reproduced |",
        "|---|---:|",
        f"| <T> stage | {100 * np.mean(parsed[:, 0] == truth[:, 0]):.1f}% |",
        f"| <A> good/bad | {100 * np.mean(parsed[:, 1] == truth[:, 1]):.1f}% |",
        f"| <M> all slots | {100 * np.mean(np.all(parsed[:, 2:] == truth[:, 2:], 1)):.1f}% |",
        f"| <M> per slot | {100 * np.mean(parsed[:, 2:] == truth[:, 2:]):.1f}% |",
        f"| whole structure | {100 * np.mean(np.all(parsed == truth, 1)):.1f}% |",
    ]
    print(f"\n### generate(s, a) on {len(index)} held-out transitions\n")
    print("\n".join(rows))
    print(f"\nexample: `{texts[0]}`  \ntruth:   `{test.labels[int(index[0])]}`")

    expert = general.subset(general.is_expert)
    index = torch.randperm(len(expert), generator=pick)[: min(500, len(expert))]
    targets = critic.targets(expert)
    obs = normalizer.obs(expert.obs[index])
    base = normalizer.action(expert.action[index])
    noise = torch.randn(base.shape, generator=pick)
    rows = ["| σ (normalized action units) | mean ℓ_CE of the expert label |", "|---:|---:|"]
    with torch.no_grad():
        for sigma in (0.0, 0.05, 0.1, 0.2, 0.5, 1.0):
            action = (base + sigma * noise).clamp(-1, 1)
            loss = critic.loss(obs, action, take(targets, index, torch.device("cpu")))
            rows.append(f"| {sigma:g} | {float(loss.mean()):.3f} |")
    print(f"\n### Discriminativeness on {len(index)} expert transitions\n")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
