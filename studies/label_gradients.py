"""Which parts of the label carry the captioner's action gradient?

    python studies/label_gradients.py --task boxclose --root data/minari --protocol cpu-v2 \
        --critics runs/critics

ℓ_CE (Eq. ℓ_CE) is the mean token cross-entropy of the label, so it splits exactly into the
tokens of its sentences: the first is <T> (task status), the second <A> (action quality), the
rest <M> (how to move next; the <eos> counts with the last sentence). On D_E states with the
expert action perturbed by σ (normalised units, seeded), for each part P this prints the
share of the summed gradient norms ‖∇ₐℓ_P‖ and the mean cos(−∇ₐℓ_P, a^E − a_σ), beside the
whole loss's cosine (the critic report's). The captioner is the cached one of the protocol's
``lc-bc`` (trained here if missing).
"""

from __future__ import annotations

import argparse

import torch
import torch.nn.functional as F

PARTS = ("<T>", "<A>", "<M>")


def part_masks(critic, labels: list[str], width: int) -> torch.Tensor:
    """(3, B, width) masks of the <T>, <A>, <M> tokens of each label (+ <eos> in the last)."""
    masks = torch.zeros((3, len(labels), width), dtype=torch.bool)
    for row, label in enumerate(labels):
        sentences = [s for s in label.split(". ") if s]
        total = len(critic.tokenizer(label, add_special_tokens=False)["input_ids"]) + 1
        bounds = [0, total, total, total]
        prefix = ""
        for i, sentence in enumerate(sentences[:2]):
            if i + 1 == len(sentences):
                break  # the last sentence runs to the <eos>
            prefix += sentence + ". "
            tokens = critic.tokenizer(prefix.rstrip(), add_special_tokens=False)["input_ids"]
            bounds[i + 1] = len(tokens)
        for part in range(3):
            masks[part, row, bounds[part] : min(bounds[part + 1], width)] = True
    return masks


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="boxclose")
    parser.add_argument("--root", default="data/minari")
    parser.add_argument("--protocol", default="cpu-v2")
    parser.add_argument("--critics", default="runs/critics")
    parser.add_argument("--states", type=int, default=500)
    parser.add_argument("--sigmas", default="0.05,0.1,0.2")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)

    from lcgym_algos import load_task_data, make_config
    from lcgym_algos.bench.runner import Job, load_protocol, shared_critic
    from lcgym_algos.data import Normalizer

    protocol = load_protocol(args.protocol)
    config = make_config("lc-bc", task=args.task, **protocol.overrides("lc-bc")).critic
    expert = load_task_data(args.task, "expert", args.root)
    general = load_task_data(args.task, "general", args.root)
    job = Job(args.task, "lc-bc", 0, args.protocol, "unused", args.root, (), args.critics)
    critic, path, _, _ = shared_critic(job, config, expert, general, "cpu")
    critic.prefix_cache = False  # the full pass: token losses at every position
    normalizer = Normalizer.fit(general)
    generator = torch.Generator().manual_seed(args.seed)
    rows = torch.randperm(len(expert), generator=generator)[: args.states]
    obs = normalizer.obs(expert.obs[rows])
    base = normalizer.action(expert.action[rows])
    noise = torch.randn(base.shape, generator=generator)
    labels = [expert.labels[i] for i in rows.tolist()]
    targets = critic.encode(labels)
    ids, mask = targets["ids"], targets["mask"]
    masks = part_masks(critic, labels, ids.shape[1]) & mask
    count = mask.sum(1, keepdim=True).float()
    print(
        f"{args.task}: {path.name}, {len(rows)} D_E states; token shares "
        + ", ".join(f"{p} {float(masks[i].sum() / mask.sum()):.2f}" for i, p in enumerate(PARTS))
    )
    print("| σ | whole cos | " + " | ".join(f"{p} ‖∇‖ share | {p} cos" for p in PARTS) + " |")
    print("|---:|---:|" + "---:|---:|" * len(PARTS))
    for sigma in (float(s) for s in args.sigmas.split(",")):
        moved = (base + sigma * noise).clamp(-1.0, 1.0)
        direction = base - moved
        action = moved.clone().requires_grad_(True)
        tokens = critic.token_losses(obs, action, ids)
        grads = [
            torch.autograd.grad((tokens * m / count).sum(), action, retain_graph=True)[0]
            for m in masks
        ]
        whole = sum(grads)
        norms = torch.stack([g.norm(dim=1) for g in grads])  # (3, B)
        shares = norms.sum(1) / norms.sum()
        cells = [f"{float(F.cosine_similarity(-whole, direction).mean()):.3f}"]
        for i in range(3):
            cos = F.cosine_similarity(-grads[i], direction)
            cells += [f"{float(shares[i]):.2f}", f"{float(cos.mean()):.3f}"]
        print(f"| {sigma:g} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
