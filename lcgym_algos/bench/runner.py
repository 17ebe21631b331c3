"""Benchmark runs: (task, algorithm, seed) under a protocol → one JSON record each.

A record holds the config, package versions, git commit, the machine and its numerics settings
(``machine``: CPU, the kernels torch picked, threads; :func:`lcgym.numerics.machine_info`;
absent from older records), dataset ids and hashes, per-episode evaluation results, the
training history and the wall time. Runs whose record exists are
skipped, so ``lcgym-bench run`` resumes where it stopped; a record whose config is not the
one the protocol now gives is refused (:func:`check_records`), not silently kept.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
import platform
import shutil
import subprocess
import time
import tomllib
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from importlib import metadata, resources
from pathlib import Path
from typing import Any

import torch

from lcgym.core.task import get_task
from lcgym.numerics import NUMERICS_VARIABLES, apply_numerics, machine_info
from lcgym.utils import file_sha256
from lcgym_algos.config import (
    config_changes,
    config_record,
    critic_of,
    default_record,
    resolve_config,
)

PACKAGES = ("lcgym", "torch", "numpy", "gymnasium", "metaworld", "mujoco", "minari", "transformers")


@dataclasses.dataclass(frozen=True)
class Protocol:
    """A benchmark protocol (``lcgym_algos/bench/protocols/<name>.toml``)."""

    name: str
    description: str
    dataset_scale: float | None
    """Scale of the packaged recipe the datasets must come from (None: any datasets)."""
    episodes: int
    reductions: tuple[str, ...]
    algos: dict[str, dict[str, Any]]
    eval_every: int = 0
    final_episodes: int = 0
    """Episodes of each of the last ``endpoint_evals`` evaluations (0: ``episodes``)."""
    endpoint_evals: int = 1
    """The reported success is the mean of the last this many evaluations (1: the final)."""
    version: int = 1
    """Bumped when the protocol's meaning changes; records of other versions are archived."""
    superseded_by: str | None = None
    """The protocol that replaces this one (its records are kept for reference): generated
    pages of this protocol carry a banner naming it."""
    budget: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    """Measured cost per learner (``[budget]``: ``s_per_run`` or ``s_per_run_estimate``,
    ``critic_s``, planned ``seeds``)."""
    tasks: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    """Per-task settings (``[tasks.<task>]``, keys of :data:`TASK_SETTINGS`): ``episodes``,
    the episodes of that task's evaluations before the endpoint; the endpoint's
    ``final_episodes`` and seeds stay the protocol's."""

    def episodes_for(self, task: str) -> int:
        """Episodes of ``task``'s evaluations before the endpoint (``episodes`` unless
        ``[tasks.<task>]`` sets its own)."""
        return int(self.tasks.get(get_task(task).name, {}).get("episodes", self.episodes))

    def seconds_per_run(self, algo: str) -> float | None:
        """Wall seconds of one ``algo`` run on one core from ``[budget]`` (None: not listed)."""
        entry = self.budget.get(algo, {})
        value = entry.get("s_per_run", entry.get("s_per_run_estimate"))
        return None if value is None else float(value)

    def overrides(self, algo: str, task: str | None = None) -> dict[str, Any]:
        """The protocol's flattened overrides of ``algo`` (``{"critic.epochs": 5, ...}``); a
        prefixed name without its own entry (``d3rlpy:IQLConfig``) takes ``<prefix>:*``'s.

        For a ``task``, ``critic.features`` stays on only if the task declares critic
        features: the protocol spans every task, most of which declare none.
        """
        from lcgym.core.task import get_task
        from lcgym_algos.config import flatten

        prefix, colon, _ = algo.partition(":")
        default = self.algos.get(f"{prefix}:*", {}) if colon else {}
        flat = flatten(self.algos.get(algo, default))
        if task is not None and flat.get("critic.features"):
            flat["critic.features"] = get_task(task).critic_features is not None
        return flat

    @property
    def uses_endpoint(self) -> bool:
        """Whether runs report the mean of the last evaluations (:class:`EndpointEvaluator`)
        instead of one separate final evaluation."""
        return self.endpoint_evals > 1 or self.final_episodes > 0

    def validate(self) -> None:
        """Raise ``ValueError`` on settings that cannot work together."""
        if self.endpoint_evals < 1 or self.final_episodes < 0 or self.episodes < 1:
            raise ValueError(
                f"protocol {self.name!r}: episodes and endpoint_evals must be ≥ 1, "
                "final_episodes ≥ 0"
            )
        if self.uses_endpoint and self.eval_every < 1:
            raise ValueError(
                f"protocol {self.name!r}: endpoint_evals / final_episodes need eval_every > 0"
            )
        for task, settings in self.tasks.items():
            self._validate_task(task, settings)

    def _validate_task(self, task: str, settings: Any) -> None:
        from lcgym.core.task import UnknownTaskError

        where = f"protocol {self.name!r}: [tasks.{task}]"
        try:
            name = get_task(task).name
        except UnknownTaskError as err:  # it names the known tasks
            raise ValueError(f"{where}: {err}") from None
        if name != task:
            raise ValueError(f"{where}: name the task as {name!r}")
        if not isinstance(settings, dict):
            raise ValueError(f"{where} must be a table of settings, got {settings!r}")
        unknown = sorted(set(settings) - set(TASK_SETTINGS))
        if unknown:
            known = ", ".join(TASK_SETTINGS)
            raise ValueError(f"{where}: unknown setting(s) {', '.join(unknown)}; known: {known}")
        episodes = settings.get("episodes", self.episodes)
        if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
            raise ValueError(f"{where}: episodes must be an integer ≥ 1, got {episodes!r}")
        if "episodes" in settings and self.final_episodes < 1:
            raise ValueError(
                f"{where}: episodes sets the evaluations before the endpoint only, so the "
                "protocol needs its own final_episodes > 0 for the endpoint"
            )


TASK_SETTINGS = ("episodes",)
"""The keys a protocol's ``[tasks.<task>]`` table may set."""


def packaged_protocols() -> list[str]:
    """Names of the protocols shipped in ``lcgym_algos/bench/protocols``."""
    folder = resources.files("lcgym_algos.bench") / "protocols"
    return sorted(
        p.name.removesuffix(".toml") for p in folder.iterdir() if p.name.endswith(".toml")
    )


class EndpointEvaluator:
    """Evaluations of a run whose reported success is the mean of the last few.

    Every ``eval_every`` updates (the protocol's, or the algorithm's own) and at the last
    update (the loop's schedule), ``episodes`` (the task's: :meth:`Protocol.episodes_for`)
    held-out episodes, or ``final_episodes`` for the last ``endpoint_evals`` evaluations (the
    same seeds at each: a paired design across checkpoints and learners). The last
    evaluation's per-episode records are the record's ``episodes``; no evaluation is repeated
    after training.
    """

    def __init__(
        self,
        protocol: Protocol,
        total: int,
        eval_every: int = 0,
        n_envs: int = 10,
        last_stage_start: int = 0,
        task: str | None = None,
        workers: Any = 1,
    ) -> None:
        every = eval_every or protocol.eval_every
        steps = sorted({*range(every, total + 1, every), total})
        self.endpoint_steps = steps[-protocol.endpoint_evals :]
        if self.endpoint_steps[0] <= last_stage_start:
            # a staged learner (pretrain, then fine-tune) is reported on its last stage only
            k = len(self.endpoint_steps)
            most = (total - last_stage_start - 1) // max(1, k - 1)
            raise ValueError(
                f"the endpoint evaluations (updates {self.endpoint_steps}) begin before the "
                f"last training stage (updates {last_stage_start + 1}-{total}); give this "
                f"learner an eval_every of at most {most} in the protocol"
            )
        self.episodes = protocol.episodes if task is None else protocol.episodes_for(task)
        self.final_episodes = protocol.final_episodes or protocol.episodes
        self.n_envs = n_envs
        self.workers = workers
        """Processes the rollouts spread over, or a ``RolloutPool`` the evaluations share."""
        self.last_records: list[Any] = []

    def __call__(self, learner: Any) -> dict[str, float]:
        from lcgym_algos.evaluation import evaluate, success_rate

        final = learner.step >= self.endpoint_steps[0]
        episodes = self.final_episodes if final else self.episodes
        self.last_records = evaluate(
            learner, episodes=episodes, n_envs=self.n_envs, workers=self.workers
        )
        lengths = [r.length for r in self.last_records]
        return {
            "success": success_rate(self.last_records),
            "length": sum(lengths) / len(lengths),
            "episodes": float(episodes),
        }

    def endpoint(self, history: list[dict[str, float]]) -> dict[str, Any]:
        """The endpoint evaluations found in ``history``: steps, success each, their mean."""
        rows = [r for r in history if "success" in r and r["step"] in self.endpoint_steps]
        if [r["step"] for r in rows] != self.endpoint_steps:
            raise RuntimeError(f"missing endpoint evaluations: want steps {self.endpoint_steps}")
        values = [float(r["success"]) for r in rows]
        return {
            "steps": self.endpoint_steps,
            "success_each": values,
            "episodes_each": self.final_episodes,
            "success": sum(values) / len(values),
        }


def load_protocol(name_or_path: str) -> Protocol:
    """A packaged protocol by name (``cpu``, ``paper``) or a TOML file."""
    path = Path(name_or_path)
    if path.suffix == ".toml":
        text = path.read_text()
    else:
        resource = resources.files("lcgym_algos.bench") / "protocols" / f"{name_or_path}.toml"
        if not resource.is_file():
            known = ", ".join(packaged_protocols())
            raise ValueError(f"unknown protocol {name_or_path!r}; packaged: {known}")
        text = resource.read_text()
    data = tomllib.loads(text)
    protocol = Protocol(
        name=data["name"],
        description=data.get("description", ""),
        dataset_scale=float(data["dataset_scale"]) if "dataset_scale" in data else None,
        episodes=int(data.get("episodes", 50)),
        reductions=tuple(data.get("reductions", [])),
        algos=data.get("algos", {}),
        eval_every=int(data.get("eval_every", 0)),
        final_episodes=int(data.get("final_episodes", 0)),
        endpoint_evals=int(data.get("endpoint_evals", 1)),
        version=int(data.get("version", 1)),
        superseded_by=data.get("superseded_by"),
        budget=data.get("budget", {}),
        tasks=data.get("tasks", {}),
    )
    protocol.validate()
    return protocol


@dataclasses.dataclass(frozen=True)
class Job:
    task: str
    algo: str
    seed: int
    protocol: str
    out: str
    root: str | None = None
    extra: tuple[tuple[str, Any], ...] = ()
    critics: str | None = None
    expert_fraction: float = 1.0
    """Share of the D_E episodes the policy trains on (data-scarcity runs; D_G unchanged)."""
    pseudo_expert: int = 0
    """N > 0: the policy's D_E is the pseudo-expert partition of N of D_G instead of D_E (the
    paper's Table 4; :func:`ensure_pseudo_expert`); D_G and the critics unchanged."""
    label_rule: str = "paper"
    """The task's label rule (``Task.rule_names``): D_E and D_G are the task's datasets
    relabelled with it (:func:`ensure_relabelled`); the same observations and actions."""

    def dataset_id(self, kind: str) -> str:
        """The id of the job's ``expert`` or ``general`` dataset (its label rule's; D_G with
        :attr:`general_tag`'s ``-<tag>``)."""
        from lcgym.data.relabel import rule_dataset_id
        from lcgym.data.subset import tagged_id

        dataset_id = rule_dataset_id(get_task(self.task).dataset_id(kind), self.label_rule)
        if kind == "general" and self.general_tag:
            return tagged_id(dataset_id, self.general_tag)
        return dataset_id

    eval_workers: int = 1
    """Processes each evaluation's episodes spread over (a run mechanic: the same records)."""
    general_tag: str = ""
    """Non-empty: D_G is the task's ``general-<tag>-v<N>`` (e.g. a behaviour subset written by
    ``lcgym subset --tag``) for the critics, the policy and its partitions; D_E unchanged."""
    pseudo_expert_span: str = "episode"
    """How a pseudo-expert run reaches (:data:`lcgym.data.pseudo_expert.SPANS`)."""

    @property
    def record_path(self) -> Path:
        name = load_protocol(self.protocol).name
        folder = Path(self.out) / "records" / name / self.task / self.algo
        if self.expert_fraction < 1.0:  # kept apart from the main table's records
            folder = folder / f"expert{self.expert_fraction:g}"
        if self.general_tag:
            folder = folder / f"{GENERAL_FOLDER}{self.general_tag}"
        if self.pseudo_expert:
            span = "" if self.pseudo_expert_span == "episode" else f"{self.pseudo_expert_span}-"
            folder = folder / f"{PSEUDO_EXPERT_PREFIX}{span}n{self.pseudo_expert}"
        if self.label_rule != "paper":
            folder = folder / f"{RULE_FOLDER}{self.label_rule}"
        return folder / f"seed{self.seed}.json"


PSEUDO_EXPERT_PREFIX = "pseudo-expert-"
"""Records of pseudo-expert runs lie in ``<algo>/pseudo-expert-n<N>/`` (span ``stream``:
``pseudo-expert-stream-n<N>/``), apart from the main table's, as the data-scarcity runs'
``<algo>/expert<f>/``."""

GENERAL_FOLDER = "general-"
"""Records of runs on a tagged D_G (:attr:`Job.general_tag`) lie in ``<algo>/general-<tag>/``."""

RULE_FOLDER = "rule-"
"""Records of runs on another label rule's datasets lie in ``.../rule-<name>/``."""


def ensure_relabelled(task: str, rule: str, root: str | None) -> dict[str, str]:
    """``{kind: id}`` of the task's D_E and D_G relabelled with label ``rule`` under ``root``
    (:func:`lcgym.data.relabel.rule_dataset_id`), written from the paper-rule datasets if
    missing (deterministic: no simulation). One found must come from the dataset there now
    (its recorded source checksum), else ValueError. The paper's rule: the datasets as built.
    """
    from lcgym.data import datasets_root
    from lcgym.data.relabel import relabel_dataset, rule_dataset_id
    from lcgym.data.verify import dataset_checksum, read_metadata

    spec = get_task(task)
    spec.labeler(rule)  # UnknownLabelRuleError names the task's rules
    base = datasets_root(root)
    ids = {}
    for kind in ("expert", "general"):
        source = spec.dataset_id(kind)
        target = rule_dataset_id(source, rule)
        ids[kind] = target
        if target == source:
            continue
        if not (base / target).exists():
            try:
                relabel_dataset(source, target, root=base, rule=rule)
            except FileExistsError:  # another run wrote it meanwhile
                pass
        block = read_metadata(target, base).get("lcgym", {})
        if block.get("source_content_sha256") != dataset_checksum(source, base):
            raise ValueError(
                f"{target} under {base} is not {source} there now relabelled; remove it and "
                "rerun to relabel it"
            )
    return ids


def ensure_tagged(task: str, tag: str, root: str | None) -> str:
    """The id of the task's tagged D_G ``general-<tag>-v<N>`` (:attr:`Job.general_tag`); it
    must exist under ``root`` (FileNotFoundError saying how to write one)."""
    from lcgym.data import datasets_root
    from lcgym.data.subset import tagged_id

    general = get_task(task).dataset_id("general")
    target = tagged_id(general, tag)
    if not (datasets_root(root) / target).exists():
        raise FileNotFoundError(
            f"no {target} under {datasets_root(root)}: write it first, e.g. `lcgym subset "
            f"{general} --behaviours <names> --tag {tag} --root <root>`"
        )
    return target


def ensure_pseudo_expert(
    task: str, n: int, root: str | None, source: str | None = None, span: str = "episode"
) -> str:
    """The id of the pseudo-expert partition of N (runs of ``span``) of the task's D_G (or
    ``source``) under ``root`` (:func:`lcgym.data.pseudo_expert_id`), written from D_G if
    missing (deterministic: the same D_G gives the same partition). One found must come from
    the D_G there now (its recorded source checksum) under that span, else ValueError."""
    from lcgym.data import datasets_root, pseudo_expert_dataset, pseudo_expert_id
    from lcgym.data.verify import dataset_checksum, read_metadata

    base = datasets_root(root)
    source = source or get_task(task).dataset_id("general")
    target = pseudo_expert_id(source, n, span)
    if not (base / target).exists():
        try:
            pseudo_expert_dataset(source, n, target, base, span)
        except FileExistsError:  # another run wrote it meanwhile
            pass
    block = read_metadata(target, base).get("lcgym", {})
    recorded = (block.get("n"), block.get("span", "episode"), block.get("source_content_sha256"))
    if recorded != (n, span, dataset_checksum(source, base)):
        raise ValueError(
            f"{target} under {base} is not the {span} partition of N = {n} of the {source} "
            "there now; remove it and rerun to rebuild it"
        )
    return target


def versions() -> dict[str, str]:
    found = {"python": platform.python_version()}
    for package in PACKAGES:
        try:
            found[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            continue
    return found


CODE_SUFFIXES = (".py", ".toml")
"""Untracked files that make a tree ``+dirty``: code and configs. Others (the records,
checkpoints and datasets a run writes into its tree) are not code that ran."""


@functools.cache
def git_commit() -> str:
    """HEAD of the source tree when first asked (a run asks at its start), ``+dirty`` if the
    tree had uncommitted changes to tracked files or untracked code (:data:`CODE_SUFFIXES`)."""
    here = Path(__file__).resolve().parent

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", *args], capture_output=True, text=True, check=True, cwd=here
        ).stdout.strip()

    try:
        head = git("rev-parse", "HEAD")
        status = git("status", "--porcelain", "--untracked-files=all").splitlines()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+dirty" if any(map(_is_code_change, status)) else "")


def _is_code_change(status_line: str) -> bool:
    """A ``git status --porcelain`` line that changes what runs (see :data:`CODE_SUFFIXES`)."""
    return not status_line.startswith("??") or status_line.rstrip('"').endswith(CODE_SUFFIXES)


def ensure_datasets(task: str, scale: float | None, root: str | None) -> None:
    """Build the task's datasets (recipe × ``scale``) if they are missing; refuse datasets
    built from another recipe (e.g. a 5%-scale build under a full-scale protocol). With
    ``scale`` None any existing datasets are used (missing ones are built at full scale)."""
    from lcgym.data import build, datasets_root, load_recipe

    spec = get_task(task)
    base = datasets_root(root)
    recipe = load_recipe(spec.name)
    recipe = recipe if scale in (None, 1.0) else recipe.scaled(scale)
    if all((base / spec.dataset_id(k)).exists() for k in ("expert", "general")):
        if scale is not None:
            _check_recipe(spec, base, recipe, scale)
        return
    build(recipe, root=base, overwrite=True)


def _check_recipe(spec: Any, base: Path, recipe: Any, scale: float) -> None:
    """The stored datasets' recipe (their metadata) must be the one the protocol asks for."""
    from lcgym.data.verify import read_metadata

    for kind in ("expert", "general"):
        stored = read_metadata(spec.dataset_id(kind), base).get("lcgym", {}).get("recipe")
        if stored is None:
            raise ValueError(
                f"{spec.dataset_id(kind)} under {base} records no lcgym recipe; rebuild with "
                f"`lcgym build {spec.name} --overwrite --root {base}`"
            )
        if stored != recipe.to_dict():
            raise ValueError(
                f"{spec.dataset_id(kind)} under {base} was built from another recipe "
                f"({stored['expert_episodes']} expert episodes) than the protocol's "
                f"dataset_scale {scale:g} ({recipe.expert_episodes}); rebuild with `lcgym build "
                f"{spec.name} --overwrite{'' if scale == 1.0 else f' --scale {scale:g}'} "
                f"--root {base}` or use another --root"
            )


CRITIC_CACHE_VERSION = 3
"""Bumped when the same critic config would train a different critic (v2: the critic's own
random stream; v3: one critic per (task, config, D_G content, normaliser), shared across
policy seeds, trained from the critic stream of seed :data:`CRITIC_SEED`, with its report);
cached critics of other versions are never reused."""

CRITIC_SEED = 0
"""The bench trains every critic from ``critic_seed(CRITIC_SEED)`` (the critic that
``lcgym-train`` trains for policy seed 0) and shares it across policy seeds: the paper's
seeds vary the policy."""


CRITIC_CHECKPOINT_EVERY = 500
"""Critic updates between the bench's critic checkpoints."""

REPORT_STREAM = 0x2E907
"""Spawn key of the critic report's random stream (states and perturbations it draws)."""


def data_checksum(data: Any) -> str:
    """SHA-256 of a ``TransitionData``'s content a critic trains on: obs, action, labels,
    codes, label_reward and episode ids (deterministic: raw little-endian bytes)."""
    digest = hashlib.sha256()
    for name in ("obs", "action", "codes", "label_reward", "episode"):
        tensor = getattr(data, name).detach().cpu().contiguous()
        digest.update(f"{name}:{tuple(tensor.shape)}:{tensor.dtype}".encode())
        digest.update(tensor.numpy().astype(tensor.numpy().dtype.newbyteorder("<")).tobytes())
    digest.update("\n".join(data.labels).encode())
    return digest.hexdigest()


def normalizer_checksum(normalizer: Any) -> str:
    """SHA-256 of a ``Normalizer``'s buffers (name, shape and float32 bytes)."""
    digest = hashlib.sha256()
    for name, buffer in sorted(normalizer.state_dict().items()):
        tensor = buffer.detach().cpu().to(torch.float32).contiguous()
        digest.update(f"{name}:{tuple(tensor.shape)}".encode())
        digest.update(tensor.numpy().tobytes())
    return digest.hexdigest()


def critic_path(
    job: Job,
    critic_config: Any,
    general: Any = None,
    normalizer: Any = None,
    expert: Any = None,
) -> Path:
    """Where the trained critic of a job lives in the shared cache.

    Keyed by the critic config (:func:`~lcgym_algos.critics.base.cache_fields`: ablation
    fields count only off their defaults), :data:`CRITIC_CACHE_VERSION`, the content checksum
    of the data it trains on (:func:`data_checksum` of
    :func:`~lcgym_algos.critics.base.critic_data`: D_G, or ``expert`` with
    ``train_on="expert"``) and the normaliser's buffers (:func:`normalizer_checksum`), not by
    the policy seed: a rebuilt dataset never reuses a stale critic, and all seeds of a
    (task, critic config, data) share one. ``general`` / ``normalizer`` default to the job's
    D_G and ``Normalizer.fit`` of it; ``expert`` (needed with ``train_on="expert"``) to none.
    """
    from lcgym_algos.critics.base import cache_fields, critic_data
    from lcgym_algos.data import Normalizer, load_task_data

    if general is None:
        general = load_task_data(job.task, root=job.root, dataset_id=job.dataset_id("general"))
    if normalizer is None:
        normalizer = Normalizer.fit(general)
    if critic_config.train_on == "expert" and expert is None:
        raise ValueError("critic.train_on='expert': the critic's cache key needs its D_E")
    payload = json.dumps(
        {
            "config": cache_fields(critic_config),
            "version": CRITIC_CACHE_VERSION,
            "data": data_checksum(critic_data(critic_config, expert, general)),
            "normalizer": normalizer_checksum(normalizer),
        },
        sort_keys=True,
    )
    key = hashlib.sha256(payload.encode()).hexdigest()[:12]
    name = load_protocol(job.protocol).name
    base = Path(job.critics) if job.critics else Path(job.out) / "critics"
    return base / name / job.task / f"{critic_config.kind}-{key}.pt"


def report_path(critic_file: Path) -> Path:
    """The critic report's JSON beside a cached critic (``<critic>.report.json``)."""
    return critic_file.with_suffix(".report.json")


def shared_critic(
    job: Job,
    critic_config: Any,
    expert: Any,
    general: Any,
    device: torch.device | str = "cpu",
    progress: bool = False,
    train_expert: Any = None,
) -> tuple[Any, Path, bool, dict[str, Any]]:
    """The job's critic from the cache, or trained once (seed :data:`CRITIC_SEED`), saved,
    and reported (:func:`lcgym_algos.critics.report.critic_report`, JSON beside the .pt).

    It trains on :func:`~lcgym_algos.critics.base.critic_data`: D_G, or ``train_expert``
    (default ``expert``: the policy's D_E) with ``critic.train_on="expert"``.
    Returns (frozen critic, its file, whether it was reused, its report).
    """
    from lcgym.data.collection import file_lock
    from lcgym_algos.data import Normalizer

    normalizer = Normalizer.fit(general).to(device)
    train_expert = expert if train_expert is None else train_expert
    path = critic_path(job, critic_config, general, normalizer, train_expert)
    # runs of several seeds in parallel share the critic: the first trains it, the others wait
    with file_lock(critic_lock(path), blocking=True, what=f"training of {path.name}"):
        return _cached_critic(
            job, critic_config, expert, general, normalizer, train_expert, path, device, progress
        )


def critic_lock(path: Path) -> Path:
    """The lock file of the critic cache entry ``path`` (held while it is trained)."""
    return path.with_name(path.name + ".lock")


def _cached_critic(
    job: Job,
    critic_config: Any,
    expert: Any,
    general: Any,
    normalizer: Any,
    train_expert: Any,
    path: Path,
    device: torch.device | str,
    progress: bool,
) -> tuple[Any, Path, bool, dict[str, Any]]:
    """:func:`shared_critic`'s body, under the entry's lock."""
    from lcgym_algos.critics import load_critic, make_critic, save_critic
    from lcgym_algos.critics.base import critic_data, label_texts
    from lcgym_algos.critics.report import critic_report
    from lcgym_algos.sampling import critic_seed, stream_seed

    reused = path.exists()
    if reused:
        critic = load_critic(critic_config, job.task, path, device)
    else:
        data = critic_data(critic_config, train_expert, general)
        generator = torch.Generator().manual_seed(critic_seed(CRITIC_SEED))
        critic = make_critic(critic_config, job.task, label_texts(critic_config, data), generator)
        critic.to(device)
        # a killed bench resumes the critic's training too (checkpoint beside the cache file)
        checkpoint = path.with_name(path.name + ".ckpt")
        critic.fit(data, normalizer, generator, progress, checkpoint, CRITIC_CHECKPOINT_EVERY)
        critic.freeze()
        save_critic(critic, path)
        checkpoint.unlink(missing_ok=True)
    report_file = report_path(path)
    if report_file.exists():
        report = json.loads(report_file.read_text())
    else:
        started = time.perf_counter()
        generator = torch.Generator().manual_seed(stream_seed(CRITIC_SEED, REPORT_STREAM))
        report = critic_report(critic, general, expert, normalizer, get_task(job.task), generator)
        report["wall_time_s"] = time.perf_counter() - started
        tmp = report_file.with_suffix(".tmp")
        tmp.write_text(json.dumps(report, indent=1))
        tmp.replace(report_file)
    return critic, path, reused, report


def job_overrides(job: Job, protocol: Protocol) -> tuple[dict[str, Any], int]:
    """The config overrides of one run (protocol, then the job's own) and its evaluation
    interval in updates (0: evaluate only at the end); checkpoints follow evaluations."""
    overrides = {**protocol.overrides(job.algo, job.task), **dict(job.extra)}
    every = int(overrides.get("eval_every", protocol.eval_every))  # an algo's own wins
    if every:
        overrides["eval_every"] = every
    overrides["checkpoint_every"] = every
    return overrides, every


def job_config(job: Job) -> dict[str, Any]:
    """The resolved learner config a run of ``job`` trains with (as in its record)."""
    overrides, _ = job_overrides(job, load_protocol(job.protocol))
    layer = {**overrides, "task": job.task, "seed": job.seed}
    config, run, _ = resolve_config(job.algo, layers=[("job", layer)])
    return config_record(config, run)


def same_run(new: dict[str, Any], ref: dict[str, Any]) -> dict[str, bool]:
    """Which parts of two records of one job agree: the evaluated episodes, the success, the
    history (its wall-clock ``time`` column aside) and the config (as stored: a field on one
    side only, added or retired, is no difference)."""
    return {
        "episodes": new["episodes"] == ref["episodes"],
        "success": new["success"] == ref["success"],
        "history": _untimed(new["history"]) == _untimed(ref["history"]),
        "config": not config_changes(ref["config"], new["config"]),
    }


def _untimed(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{k: v for k, v in row.items() if k != "time"} for row in rows]


class StaleRecordError(ValueError):
    """A run's record was trained with a config other than the one its protocol gives now."""


RUN_MECHANICS = frozenset({"checkpoint_every", "log_every"})
"""Config fields that do not change what a run learns (resumes are bit-identical)."""


def check_records(jobs: Iterable[Job]) -> None:
    """Refuse records whose config differs from the job's (e.g. after a protocol change) or
    that trained on other datasets (an older version); one line names each stale record and
    its changed fields."""
    stale = []
    for job in jobs:
        record = json.loads(job.record_path.read_text())
        changes = config_changes(
            record.get("config", {}),
            job_config(job),
            ignore=RUN_MECHANICS,
            defaults=default_record(job.algo),
        )
        changes += dataset_changes(record, job)
        if changes:
            stale.append(f"{job.record_path} ({'; '.join(changes)})")
    if stale:
        shown = " | ".join(stale[:SHOWN_STALE])
        more = f" and {len(stale) - SHOWN_STALE} more" if len(stale) > SHOWN_STALE else ""
        raise StaleRecordError(
            f"{len(stale)} record(s) were trained with another config than their protocol "
            f"gives now: {shown}{more}; move them to an archive folder to rerun them, "
            "or use another --out"
        )


def dataset_changes(record: dict[str, Any], job: Job) -> list[str]:
    """``datasets.<kind>: <recorded id> -> <the job's id>`` for each dataset a record names
    that is not the job's now (e.g. ``general-v1`` after the task's datasets became ``-v2``).
    Records from before the field name none."""
    from lcgym.data import pseudo_expert_id

    wanted = {kind: job.dataset_id(kind) for kind in ("expert", "general")}
    recorded = {kind: entry["id"] for kind, entry in (record.get("datasets") or {}).items()}
    if job.pseudo_expert:
        wanted["pseudo_expert"] = pseudo_expert_id(
            wanted["general"], job.pseudo_expert, job.pseudo_expert_span
        )
        if record.get("pseudo_expert"):
            recorded["pseudo_expert"] = record["pseudo_expert"]["id"]
    return [
        f"datasets.{kind}: {recorded[kind]} -> {wanted[kind]}"
        for kind in wanted
        if kind in recorded and recorded[kind] != wanted[kind]
    ]


SHOWN_STALE = 5
"""Stale records named in the error line (the rest are counted)."""


def run_job(job: Job) -> dict[str, Any]:
    """Train and evaluate one (task, algo, seed); writes and returns its record.

    A critic comes from :func:`shared_critic` (trained once per task, critic config and D_G,
    shared across seeds); its report is copied into the record (``record["critic"]``).
    """
    from lcgym.data import datasets_root
    from lcgym.data.verify import dataset_checksum, read_metadata
    from lcgym_algos import evaluate, load_task_data, make_evaluator, make_learner, success_rate
    from lcgym_algos.data import episode_fraction
    from lcgym_algos.evaluation import RolloutPool
    from lcgym_algos.loop import policy_bounds
    from lcgym_algos.sampling import EXPERT_SUBSET_STREAM, stream_seed

    torch.set_num_threads(1)
    if job.record_path.exists():
        return json.loads(job.record_path.read_text())
    apply_numerics()  # --numerics reproducible: oneDNN off (the environment came before torch)
    commit = git_commit()
    protocol = load_protocol(job.protocol)
    started = time.perf_counter()
    overrides, every = job_overrides(job, protocol)
    learner = make_learner(job.algo, task=job.task, seed=job.seed, **overrides)
    ensure_relabelled(job.task, job.label_rule, job.root)  # once per rule: later runs find it
    expert = load_task_data(job.task, root=job.root, dataset_id=job.dataset_id("expert"))
    general = load_task_data(job.task, root=job.root, dataset_id=job.dataset_id("general"))
    partition = None
    if job.pseudo_expert:
        partition = ensure_pseudo_expert(
            job.task, job.pseudo_expert, job.root, job.dataset_id("general"), job.pseudo_expert_span
        )
        policy_expert = load_task_data(job.task, root=job.root, dataset_id=partition)
    else:
        policy_expert = episode_fraction(
            expert, job.expert_fraction, stream_seed(job.seed, EXPERT_SUBSET_STREAM)
        )
    # the evaluator first: a protocol it refuses fails before any critic trains
    evaluator: Any = None
    pool = RolloutPool(job.eval_workers)
    if protocol.uses_endpoint:
        total, start = policy_bounds(learner, len(policy_expert), len(general))
        evaluator = EndpointEvaluator(
            protocol, total, every, last_stage_start=start, task=job.task, workers=pool
        )
    elif every:
        evaluator = make_evaluator(protocol.episodes, workers=pool)
    critic_info = None
    critic_config = critic_of(learner.config)
    if critic_config is not None:
        # trained on D_G alone (the same entry for every N); the report reads the true D_E
        critic, critic_file, critic_reused, critic_rep = shared_critic(
            job, critic_config, expert, general, learner.device, train_expert=policy_expert
        )
        learner.critic = critic
        critic_info = {
            "file": str(critic_file),
            "reused": critic_reused,
            "seed": CRITIC_SEED,
            "report": critic_rep,
        }
    # a killed run resumes from its last evaluation (checkpoints next to the record)
    checkpoint_dir = job.record_path.with_suffix(".ckpt")
    resumed = (checkpoint_dir / "checkpoint.pt").exists()
    with pool:
        learner.fit(
            policy_expert,
            general,
            evaluator=evaluator,
            checkpoint_dir=checkpoint_dir,
            progress=False,
        )
        if protocol.uses_endpoint:
            if not evaluator.last_records:  # killed after the last update, before the record
                evaluator.last_records = evaluate(
                    learner, episodes=evaluator.final_episodes, workers=pool
                )
            records, endpoint = evaluator.last_records, evaluator.endpoint(learner.history)
            success = endpoint["success"]
        else:
            records, endpoint = evaluate(learner, episodes=protocol.episodes, workers=pool), None
            success = success_rate(records)
    base = datasets_root(job.root)
    spec = get_task(job.task)
    pseudo_expert = None
    if partition is not None:
        block = read_metadata(partition, base)["lcgym"]
        pseudo_expert = {
            "n": job.pseudo_expert,
            "span": job.pseudo_expert_span,
            "id": partition,
            "content_sha256": dataset_checksum(partition, base),
            **{k: block["partition"][k] for k in ("expert_accuracy", "kept_steps", "runs")},
        }
    record = {
        "task": spec.name,
        "algo": job.algo,
        "seed": job.seed,
        "protocol": protocol.name,
        "config": config_record(learner.config, learner.run),
        "versions": versions(),
        "git_commit": commit,
        # what the numbers' last bits depend on (records before this field lack it)
        "machine": machine_info(),
        "datasets": {
            kind: {
                "id": job.dataset_id(kind),
                "sha256": file_sha256(base / job.dataset_id(kind) / "data" / "main_data.hdf5"),
                "content_sha256": dataset_checksum(job.dataset_id(kind), base),
            }
            for kind in ("expert", "general")
        },
        "label_rule": job.label_rule,
        "protocol_version": protocol.version,
        "expert_fraction": job.expert_fraction,
        "expert_episodes": int(policy_expert.episode.unique().numel()),
        "pseudo_expert": pseudo_expert,
        "episodes": [dataclasses.asdict(r) for r in records],
        "success": success,
        "endpoint": endpoint,
        "history": learner.history,
        "critic": critic_info,
        "wall_time_s": time.perf_counter() - started,
        "resumed": resumed,
    }
    job.record_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = job.record_path.with_suffix(".tmp")
    tmp.write_text(json.dumps(record, indent=1))
    tmp.replace(job.record_path)
    shutil.rmtree(checkpoint_dir, ignore_errors=True)
    return record


def make_jobs(
    tasks: Sequence[str],
    algos: Sequence[str],
    seeds: Iterable[int],
    protocol: str,
    out: str,
    root: str | None = None,
    extra: dict[str, Any] | None = None,
    critics: str | None = None,
    expert_fractions: Sequence[float] = (1.0,),
    pseudo_experts: Sequence[int] = (),
    label_rule: str = "paper",
    eval_workers: int = 1,
    general_tag: str = "",
    pseudo_expert_span: str = "episode",
) -> list[Job]:
    """Seed-major job list; runs whose record exists are dropped, after checking that the
    record's config is the one the protocol gives now (:class:`StaleRecordError` if not).
    Every (task, algo)'s config is resolved first: a bad override is a ValueError naming it.

    ``critics``: folder of trained critics shared across runs (default ``<out>/critics``).
    ``expert_fractions``: shares of the D_E episodes (data-scarcity runs; 1.0 = the main
    table's runs, shared with it). ``pseudo_experts``: values of N; given, the runs take the
    pseudo-expert partition of each N as D_E (:attr:`Job.pseudo_expert`) instead.
    ``label_rule``: every run trains on the tasks' datasets relabelled with that rule
    (:attr:`Job.label_rule`); each task must offer it.
    ``eval_workers``: processes per run's evaluations (:attr:`Job.eval_workers`).
    ``general_tag``: D_G is the tasks' ``general-<tag>`` dataset (:attr:`Job.general_tag`;
    with the paper's label rule only). ``pseudo_expert_span``: how the partitions' runs reach
    (:attr:`Job.pseudo_expert_span`).
    """
    if eval_workers < 1:
        raise ValueError(f"evaluation workers must be at least 1, got {eval_workers}")
    for fraction in expert_fractions:
        if not 0.0 < fraction <= 1.0:
            raise ValueError(f"expert fractions must be in (0, 1], got {fraction}")
    from lcgym.data.pseudo_expert import check_n, check_span
    from lcgym.data.subset import tagged_id

    for n in pseudo_experts:
        check_n(n)
    check_span(pseudo_expert_span)
    if pseudo_expert_span != "episode" and not pseudo_experts:
        raise ValueError("a pseudo-expert span needs pseudo-expert runs (--pseudo-expert N)")
    if general_tag:
        tagged_id("x-v1", general_tag)  # a bad tag is a ValueError naming it
        if label_rule != "paper":
            raise ValueError("a tagged D_G takes the paper's label rule (relabel it first)")
    if pseudo_experts and tuple(expert_fractions) != (1.0,):
        raise ValueError("pseudo-expert runs take all of their partition: no expert fractions")
    partitions = [(1.0, n) for n in pseudo_experts] or [(f, 0) for f in expert_fractions]
    from lcgym_algos.registry import learner_spec

    for algo in algos:
        learner_spec(algo)  # UnknownLearnerError names the known ones (prefixed names resolve)
    for task in tasks:
        get_task(task).labeler(label_rule)  # UnknownLabelRuleError names the task's rules
    frozen = tuple(sorted((extra or {}).items()))
    jobs = [
        Job(
            get_task(t).name,
            a,
            s,
            protocol,
            out,
            root,
            frozen,
            critics,
            f,
            n,
            label_rule=label_rule,
            eval_workers=eval_workers,
            general_tag=general_tag,
            pseudo_expert_span=pseudo_expert_span,
        )
        for s in seeds
        for f, n in partitions
        for t in tasks
        for a in algos
    ]
    for job in {(job.task, job.algo): job for job in jobs}.values():
        job_config(job)  # a bad override (steps=abc) fails here, before any run or dry run
    done = [job.record_path.exists() for job in jobs]
    check_records(job for job, finished in zip(jobs, done, strict=True) if finished)
    return [job for job, finished in zip(jobs, done, strict=True) if not finished]


def run_local(jobs: Sequence[Job], workers: int | None = None) -> list[dict[str, Any]]:
    """Run jobs in local processes (one torch thread each; default: one per core)."""
    workers = workers or os.cpu_count() or 1
    if workers == 1:
        return [run_job(job) for job in jobs]
    results = []
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(run_job, job): job for job in jobs}
        for future in as_completed(futures):
            record = future.result()
            results.append(record)
            print(
                f"done {record['task']} {record['algo']} seed{record['seed']}: "
                f"{100 * record['success']:.0f}%",
                flush=True,
            )
    return results


def run_critics_first(jobs: Sequence[Job], workers: int | None = None) -> list[dict[str, Any]]:
    """:func:`run_local`, first one job per (learner, bench folder, label rule), then the
    rest: where those groups train different critics, the workers train them side by side,
    and the later jobs reuse the cache (a second job of one critic would wait on its lock)."""
    first: dict[tuple[str, str, str], Job] = {}
    for job in jobs:
        first.setdefault((job.algo, job.out, job.label_rule), job)
    leading = list(first.values())
    return run_local(leading, workers) + run_local(
        [job for job in jobs if job not in leading], workers
    )


def run_ray(jobs: Sequence[Job], address: str | None = None) -> list[dict[str, Any]]:
    """Run jobs as Ray tasks (``pip install 'lcgym[ray]'``), one CPU each."""
    from lcgym.utils import require

    require("ray", "lcgym[ray]")
    import ray

    started_here = not ray.is_initialized()
    if started_here:
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    try:
        # the workers start with this process's numerics variables (read when torch loads)
        env = {k: os.environ[k] for k in NUMERICS_VARIABLES if k in os.environ}
        options = {"runtime_env": {"env_vars": env}} if env else {}
        remote = ray.remote(num_cpus=1, **options)(run_job)
        return ray.get([remote.remote(job) for job in jobs])
    finally:
        if started_here:
            ray.shutdown()
