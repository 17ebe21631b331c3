"""The critic report: is a trained critic worth its name? (issue 11, "Critics worth their name")

The critique loss L_LC = [E ℓ(s, π_θ(s)) − sg(E ℓ(s, a^E))]_+ (Eq. lc_loss; Eq.
reward_critique_loss for R_φ) only helps the policy if the frozen critic's per-sample loss ℓ
(i) tells good from bad actions and (ii) has a gradient in the action that points back to the
expert's. :func:`critic_report` measures both, for every registered critic kind (each kind's
predictions come from the hooks of its :class:`~lcgym_algos.critics.registry.CriticSpec`):

**Held-out D_G episodes** (a seeded episode split the critic did not train on, the same
:func:`~lcgym_algos.critics.base.holdout_split` as training; ``in_sample`` is True when the
critic trained on all of D_G):

* <A> balanced accuracy and AUC, beside the base rate (the share of good <A>):
  the classifier's <A> head (P(good)); the reward model's score R_φ(s, a) (threshold halfway
  between the largest bad and the smallest good label reward, 0.5 for progress in [0, 1]);
  the captioner's ℓ_CE of the good vs the bad variant of the true label (score
  ℓ(bad) − ℓ(good), threshold 0) and, apart, its greedy ``generate`` parsed back to codes;
* <T> accuracy (classifier head; reward: the stage whose label reward is nearest the score,
  given the predicted <A>; captioner: ``generate``) beside the majority-stage rate;
* per-slot <M> accuracy (classifier heads, captioner ``generate``) beside the share of the
  slot's most frequent class.

**D_E states, the expert action perturbed** a_σ = clip(a^E + σ ε, −1, 1), ε ~ N(0, I) in the
critic's normalised action space, for each σ:

* ``loss_rise``: mean ℓ(s, a_σ) − ℓ(s, a^E) (the captioner's also as summed NLL in nats,
  ``loss_rise_nats``, the mean token CE times the label's token count);
* ``worse_share``: share of a_σ with ℓ(s, a_σ) > ℓ(s, a^E);
* ``oracle_*``: agreement of "ℓ says worse" with a ground truth of "a_σ is truly worse".
  The task's exact <A> rule needs the simulator's s_{t+1}; a task may declare a
  simulator-free one (``Task.action_oracle``), e.g. MetaWorld's (Sweep, BoxClose) rule with
  the hand's next position taken as the commanded target (the P-controller's set point): bad
  iff ‖e − a_σ,xyz‖ > ‖e − p₀‖ and ≥ the reach tolerance, e = a^E,xyz (``oracle =
  "kinematic <A>"``). Other tasks fall back on the distance to the expert action, by which
  every a_σ ≠ a^E is worse (``oracle = "distance"``: the agreement then equals
  ``worse_share``);
* ``cosine``: mean cos(−∇ₐℓ(s, a_σ), a^E − a_σ) (and its share > 0): does descending the
  critic loss move the action back to the expert's (the property L_LC relies on)?

**Gate** (issue 11): <A> balanced accuracy ≥ 0.9 and mean cosine ≥ 0.5 at σ = 0.1.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from lcgym.core.critique import LabelSchema
from lcgym.core.task import Task
from lcgym.core.templates import NEGATIVE, POSITIVE, lower_first, upper_first
from lcgym_algos.critics.base import Critic, holdout_split, take
from lcgym_algos.critics.registry import critic_spec
from lcgym_algos.data import Normalizer, TransitionData

GATE_BALANCED_ACCURACY = 0.9
"""Gate: <A> balanced accuracy on held-out D_G episodes at least this."""
GATE_COSINE = 0.5
"""Gate: mean cos(−∇ₐℓ, a^E − a_σ) at σ = :data:`GATE_SIGMA` at least this."""
GATE_SIGMA = 0.1
SIGMAS = (0.02, 0.05, 0.1, 0.2)
REPORT_HOLDOUT = 0.1
"""Held-out fraction the report uses for a critic trained without one (``in_sample``)."""


# ---------------------------------------------------------------- metrics


def balanced_accuracy(truth: np.ndarray, predicted: np.ndarray) -> float:
    """Mean of the per-class recalls of binary ``truth`` (N,) by ``predicted`` (N,).

    A prediction outside {0, 1} (an unparsed critique) counts as wrong; a class absent from
    ``truth`` is left out of the mean (NaN if both are).
    """
    recalls = [float(np.mean(predicted[truth == c] == c)) for c in (0, 1) if np.any(truth == c)]
    return float(np.mean(recalls)) if recalls else math.nan


def auc(truth: np.ndarray, score: np.ndarray) -> float:
    """Area under the ROC curve of ``score`` (N,) for binary ``truth`` (N,), ties counted
    half (the Mann–Whitney statistic); NaN if one class is absent."""
    pos, neg = score[truth == 1], score[truth == 0]
    if len(pos) == 0 or len(neg) == 0:
        return math.nan
    order = np.argsort(np.concatenate([pos, neg]), kind="stable")
    values = np.concatenate([pos, neg])[order]
    ranks = np.empty(len(values))
    start = 0
    while start < len(values):  # average ranks over ties
        end = start
        while end + 1 < len(values) and values[end + 1] == values[start]:
            end += 1
        ranks[start : end + 1] = 0.5 * (start + end) + 1.0
        start = end + 1
    rank = np.empty(len(values))
    rank[order] = ranks
    return float((rank[: len(pos)].sum() - len(pos) * (len(pos) + 1) / 2) / (len(pos) * len(neg)))


def majority_rate(values: np.ndarray) -> float:
    """Share of the most frequent value (the accuracy of always guessing it)."""
    if len(values) == 0:
        return math.nan
    return float(np.unique(values, return_counts=True)[1].max() / len(values))


# ---------------------------------------------------------------- label variants


def _swap_connective(connective: str, old: str, new: str) -> str:
    if old == new:
        return connective
    source, target = (POSITIVE, NEGATIVE) if old == "positive" else (NEGATIVE, POSITIVE)
    return target[source.index(connective)] if connective in source else target[0]


def flip_optimality(schema: LabelSchema, text: str) -> str | None:
    """The label ``text`` with its <A> fragment swapped to the other pool (and the
    connectives whose pool depends on <A> swapped), everything else kept; None when no <A>
    fragment is found (default style only). Its codes are those of ``text`` with <A> flipped.
    """
    sentences = [s.strip() for s in text.strip().split(". ") if s.strip()]
    sentences = [s if s.endswith(".") else s + "." for s in sentences]
    parts: list[tuple[str | None, str]] = []
    for index, sentence in enumerate(sentences):
        if index > 0 and ", " in sentence:
            connective, body = sentence.split(", ", 1)
            parts.append((connective, body))
        else:
            parts.append((None, lower_first(sentence) if index == 0 else sentence))
    where = next(
        (
            i
            for i, (_, body) in enumerate(parts)
            if body in schema.good_action or body in schema.bad_action
        ),
        None,
    )
    if where is None:
        return None
    body = parts[where][1]
    optimal = body in schema.good_action
    source, target = (
        (schema.good_action, schema.bad_action)
        if optimal
        else (schema.bad_action, schema.good_action)
    )
    rules = schema.connectives
    out = list(sentences)
    flipped = target[source.index(body) % len(target)]
    if where == 0:
        out[0] = upper_first(flipped)
    else:
        connective = parts[where][0] or ""
        new = _swap_connective(
            connective, rules.before_action(optimal), rules.before_action(not optimal)
        )
        out[where] = f"{new}, {flipped}"
    for k, (connective, rest) in enumerate(parts[where + 1 :]):
        if connective is None:
            continue
        new = _swap_connective(
            connective, rules.before_guidance(optimal, k), rules.before_guidance(not optimal, k)
        )
        out[where + 1 + k] = f"{new}, {rest}"
    return " ".join(out)


# ---------------------------------------------------------------- predictions (the kind's hooks)


def chunks(n: int, size: int) -> list[torch.Tensor]:
    """Row indices 0 … n − 1 in pieces of ``size`` (one critic call each)."""
    return list(torch.arange(n).split(size))


@torch.no_grad()
def _held_out_scores(
    critic: Critic,
    data: TransitionData,
    normalizer: Normalizer,
    task: Task,
    chunk: int,
    max_generate: int,
) -> dict[str, Any]:
    """<A> score and predictions, <T> and <M> predictions of ``data`` (the held-out rows),
    by the ``scores`` hook of the critic's kind (:class:`~.registry.CriticSpec`)."""
    device = next(critic.parameters()).device
    obs = normalizer.obs(data.obs.to(device))
    action = normalizer.action(data.action.to(device))
    return critic_spec(critic.config.kind).scores(
        critic, obs, action, data, task, chunk, max_generate
    )


def per_slot(truth: np.ndarray, predicted: np.ndarray, schema: LabelSchema) -> dict[str, Any]:
    """Per <M> slot: accuracy of ``predicted`` (N, M) against ``truth`` (N, M), beside the
    share of the slot's most frequent class."""
    slots = [h.name for h in schema.heads[2:]]
    return {
        name: {
            "accuracy": float(np.mean(predicted[:, k] == truth[:, k])),
            "base_rate": majority_rate(truth[:, k]),
        }
        for k, name in enumerate(slots)
    }


def _held_out_report(
    critic: Critic, held: TransitionData, normalizer: Normalizer, task: Task, **kwargs: Any
) -> dict[str, Any]:
    scores = _held_out_scores(critic, held, normalizer, task, **kwargs)
    codes = held.codes.numpy()
    a_truth, t_truth = codes[:, 1], codes[:, 0]
    rows = scores.get("a_rows", np.ones(len(held), dtype=bool))
    report: dict[str, Any] = {
        "transitions": len(held),
        "episodes": int(held.episode.unique().numel()),
        "a_base_rate": float(np.mean(a_truth == 1)),
        "a_balanced_accuracy": balanced_accuracy(a_truth[rows], scores["a_pred"][rows]),
        "a_accuracy": float(np.mean(a_truth[rows] == scores["a_pred"][rows])),
        "a_auc": auc(a_truth[rows], scores["a_score"][rows]),
        "t_base_rate": majority_rate(t_truth),
    }
    if "t_pred" in scores:
        report["t_accuracy"] = float(np.mean(scores["t_pred"] == t_truth))
    if "m_pred" in scores:
        report["m"] = per_slot(codes[:, 2:], scores["m_pred"], task.schema)
    extra = critic_spec(critic.config.kind).held_out_extra
    if extra is not None:
        report.update(extra(scores, held, task))
    return report


# ---------------------------------------------------------------- perturbations


def _mean_or_nan(values: torch.Tensor) -> float:
    return float(values.mean()) if len(values) else math.nan


def _perturbation_report(
    critic: Critic,
    expert: TransitionData,
    normalizer: Normalizer,
    task: Task,
    generator: torch.Generator,
    sigmas: tuple[float, ...],
    max_expert: int,
    chunk: int,
) -> dict[str, Any]:
    device = next(critic.parameters()).device
    index = torch.randperm(len(expert), generator=generator)[: min(max_expert, len(expert))]
    sub = expert.subset(torch.isin(torch.arange(len(expert)), index))
    targets = critic.targets(sub)
    obs = normalizer.obs(sub.obs.to(device))
    base = normalizer.action(sub.action.to(device))
    noise = torch.randn(base.shape, generator=generator).to(device)
    loss_tokens = critic_spec(critic.config.kind).loss_tokens
    tokens = loss_tokens(targets).to(device) if loss_tokens is not None else None
    oracle = task.action_oracle
    states = sub.obs.to(device) if oracle is not None else None
    pieces = chunks(len(sub), chunk)
    with torch.no_grad():
        expert_loss = torch.cat(
            [critic.loss(obs[i], base[i], take(targets, i, device)) for i in pieces]
        )
    out: dict[str, Any] = {
        "states": len(sub),
        "oracle": oracle.name if oracle is not None else "distance",
        "sigmas": {},
    }
    for sigma in sigmas:
        moved = (base + sigma * noise).clamp(-1.0, 1.0)
        losses, grads = [], []
        for i in pieces:
            action = moved[i].clone().requires_grad_(True)
            loss = critic.loss(obs[i], action, take(targets, i, device))
            (grad,) = torch.autograd.grad(loss.sum(), action)
            losses.append(loss.detach())
            grads.append(grad)
        loss, grad = torch.cat(losses), torch.cat(grads)
        rise = loss - expert_loss
        direction = base - moved
        norm = grad.norm(dim=1) * direction.norm(dim=1)
        valid = norm > 0
        cosine = torch.where(valid, (-grad * direction).sum(1) / norm.clamp_min(1e-30), 0.0)
        worse = rise > 0
        if oracle is not None:
            truly = oracle.worse(states, normalizer.unaction(base), normalizer.unaction(moved))
        else:
            truly = direction.norm(dim=1) > 0
        agree = (worse == truly).float()
        row: dict[str, Any] = {
            "loss_rise": float(rise.mean()),
            "worse_share": float(worse.float().mean()),
            "oracle_worse_share": float(truly.float().mean()),
            "oracle_agreement": float(agree.mean()),
            "oracle_balanced_agreement": balanced_accuracy(
                truly.long().cpu().numpy(), worse.long().cpu().numpy()
            ),
            "cosine": float(cosine[valid].mean()) if valid.any() else 0.0,
            "cosine_positive_share": float((cosine > 0).float().mean()),
            # split by the oracle: where the label says "worse", and where it is flat
            "cosine_oracle_worse": _mean_or_nan(cosine[valid & truly]),
            "cosine_oracle_flat": _mean_or_nan(cosine[valid & ~truly]),
            "zero_gradient_share": float((~valid).float().mean()),
        }
        if tokens is not None:
            row["loss_rise_nats"] = float((rise * tokens).mean())
        out["sigmas"][f"{sigma:g}"] = row
    return out


# ---------------------------------------------------------------- the report


def gate(report: dict[str, Any]) -> dict[str, Any]:
    """The issue's gate on a report: <A> balanced accuracy ≥ 0.9 and cosine ≥ 0.5 at σ 0.1,
    with the margin of each (value − threshold)."""
    accuracy = report["held_out"]["a_balanced_accuracy"]
    row = report["perturbation"]["sigmas"].get(f"{GATE_SIGMA:g}")
    cosine = row["cosine"] if row else math.nan
    ok_a = bool(accuracy >= GATE_BALANCED_ACCURACY)
    ok_c = bool(cosine >= GATE_COSINE)
    return {
        "a_balanced_accuracy": accuracy,
        "a_margin": accuracy - GATE_BALANCED_ACCURACY,
        "cosine": cosine,
        "cosine_margin": cosine - GATE_COSINE,
        "passed": ok_a and ok_c,
    }


def critic_report(
    critic: Critic,
    general: TransitionData,
    expert: TransitionData,
    normalizer: Normalizer,
    task: Task,
    generator: torch.Generator,
    sigmas: tuple[float, ...] = SIGMAS,
    max_held_out: int = 4000,
    max_generate: int = 200,
    max_expert: int = 500,
    chunk: int = 256,
) -> dict[str, Any]:
    """Everything the critique loss relies on, measured on a trained (frozen) critic.

    Args:
        critic: a trained critic (any kind); left frozen, in eval mode.
        general: D_G (all of it: the held-out episodes are re-derived from the critic's
            ``holdout``/``split_seed``, or :data:`REPORT_HOLDOUT` with ``in_sample`` True
            when it trained on all of D_G: ``holdout`` 0, or a ``fit`` that ignores it
            unless the critic class sets ``honours_holdout``).
        expert: D_E (the perturbation states).
        normalizer: the normaliser the critic was trained with.
        task: the task (label schema, <A> rule).
        generator: draws the held-out subsample, the D_E states and the noise ε.
        sigmas: perturbation scales in normalised action units.
        max_held_out / max_generate / max_expert: sample caps (generation is the slow part).
        chunk: rows per critic call.

    Returns:
        A JSON-ready dict: ``kind``, ``in_sample``, ``held_out`` (<A>, <T>, <M> metrics with
        base rates), ``perturbation`` (per σ), ``gate``.
    """
    critic.freeze()
    # A critic whose own fit ignores ``holdout`` (today's captioner) trained on all of D_G.
    honours = type(critic).fit is Critic.fit or bool(getattr(critic, "honours_holdout", False))
    in_sample = critic.config.holdout <= 0.0 or not honours
    fraction = (critic.config.holdout if honours else 0.0) or REPORT_HOLDOUT
    _, held_mask = holdout_split(general, fraction, critic.config.split_seed)
    held_rows = torch.nonzero(held_mask).squeeze(1)
    if len(held_rows) > max_held_out:
        pick = torch.randperm(len(held_rows), generator=generator)[:max_held_out]
        held_rows = held_rows[pick.sort().values]
    mask = torch.zeros(len(general), dtype=torch.bool)
    mask[held_rows] = True
    held = general.subset(mask)
    report: dict[str, Any] = {
        "kind": critic.config.kind,
        "task": task.name,
        "in_sample": in_sample,
        "holdout": fraction,
        "held_out": _held_out_report(
            critic, held, normalizer, task, chunk=chunk, max_generate=max_generate
        ),
        "perturbation": _perturbation_report(
            critic, expert, normalizer, task, generator, tuple(sigmas), max_expert, chunk
        ),
    }
    report["gate"] = gate(report)
    if critic.history:
        report["training"] = {k: v for k, v in critic.history.items() if k != "evaluations"}
    return report


def _f(value: Any, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    return f"{value:.{digits}f}"


def format_report(report: dict[str, Any]) -> str:
    """The report as Markdown (held-out table, per-σ table, gate line)."""
    held, gate_row = report["held_out"], report["gate"]
    lines = [
        f"#### {report['task']} {report['kind']}"
        + (" (in sample: trained on all of D_G)" if report["in_sample"] else ""),
        "",
        f"Held out: {held['episodes']} episodes, {held['transitions']} transitions "
        f"(holdout {report['holdout']:g}).",
        "",
        "| metric | value | base rate |",
        "|---|---:|---:|",
        f"| <A> balanced accuracy | {_f(held['a_balanced_accuracy'])} | "
        f"{_f(held['a_base_rate'])} (share good) |",
        f"| <A> AUC | {_f(held['a_auc'])} | 0.5 |",
        f"| <A> accuracy | {_f(held['a_accuracy'])} | "
        f"{_f(max(held['a_base_rate'], 1 - held['a_base_rate']))} |",
        f"| <T> accuracy | {_f(held.get('t_accuracy'))} | {_f(held['t_base_rate'])} |",
    ]
    for name, slot in held.get("m", {}).items():
        lines.append(f"| <M> {name} | {_f(slot['accuracy'])} | {_f(slot['base_rate'])} |")
    generated = held.get("generate")
    if generated:
        lines += [
            f"| generate: <A> balanced accuracy (n={generated['samples']}) | "
            f"{_f(generated['a_balanced_accuracy'])} | unparsed {_f(generated['a_unparsed'])} |",
            f"| generate: <T> accuracy | {_f(generated['t_accuracy'])} | |",
        ]
        for name, slot in generated.get("m", {}).items():
            lines.append(
                f"| generate: <M> {name} | {_f(slot['accuracy'])} | {_f(slot['base_rate'])} |"
            )
        lines.append(f"| generate: whole structure | {_f(generated['whole'])} | |")
    perturbation = report["perturbation"]
    nats = any("loss_rise_nats" in row for row in report["perturbation"]["sigmas"].values())
    lines += [
        "",
        f"Perturbed expert actions on {perturbation['states']} D_E states "
        f"(oracle: {perturbation['oracle']}):",
        "",
        "| σ | loss rise" + (" (nats, summed)" if nats else "") + " | judged worse | "
        "oracle worse | agreement | balanced agreement | cos(−∇ₐℓ, a^E − a_σ) | cos > 0 "
        "| cos, oracle worse | cos, oracle flat |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for sigma, row in perturbation["sigmas"].items():
        rise = _f(row["loss_rise"], 4)
        if nats:
            rise += f" ({_f(row['loss_rise_nats'])})"
        lines.append(
            f"| {sigma} | {rise} | {_f(row['worse_share'])} | {_f(row['oracle_worse_share'])} "
            f"| {_f(row['oracle_agreement'])} | {_f(row['oracle_balanced_agreement'])} "
            f"| {_f(row['cosine'])} | {_f(row['cosine_positive_share'])} "
            f"| {_f(row.get('cosine_oracle_worse', math.nan))} "
            f"| {_f(row.get('cosine_oracle_flat', math.nan))} |"
        )
    verdict = "passes" if gate_row["passed"] else "misses"
    lines += [
        "",
        f"Gate ({verdict}): <A> balanced accuracy {_f(gate_row['a_balanced_accuracy'])} "
        f"(≥ {GATE_BALANCED_ACCURACY}, margin {gate_row['a_margin']:+.3f}), cosine at σ "
        f"{GATE_SIGMA:g} {_f(gate_row['cosine'])} (≥ {GATE_COSINE}, margin "
        f"{gate_row['cosine_margin']:+.3f}).",
    ]
    training = report.get("training")
    if training:
        lines.append(
            f"Training: best held-out loss {_f(training['best_held_out_loss'], 4)} at update "
            f"{training['best_step']}, stopped at {training['stopped_at']} of "
            f"{training['planned_steps']}."
        )
    return "\n".join(lines) + "\n"
