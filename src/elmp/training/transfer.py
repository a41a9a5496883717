"""Transfer to an unseen scene family: APG on sampled problems vs BC on expert data for the same
problems, against the number of problems (the paper's Cabinet / Bin study).

``run_transfer(cfg)`` (``elmp transfer``) starts from a checkpoint pre-trained on other families
and writes into ``cfg.out``:

1. ``problems.json`` — the first ``max(budgets)`` problems of the APG problem stream of
   ``cfg.env`` (training seeds ≥ 20000), in the order APG draws them;
2. APG: with ``apg_passes`` 1, one fine-tuning run (``apg.pt``, resumable) stopped at each
   budget N, a snapshot ``apg-N.pt`` after N problems (N / batch iterations), each problem seen
   once; with more passes, one run per budget from the same checkpoint (``apg-N.run``,
   resumable) cycling over the first N problems (``problems-N.json``) for ``apg_passes`` × N /
   batch iterations — as BC's ``bc_epochs`` passes over the same problems' trajectories;
3. BC: expert trajectories for the same problems (``expert.h5``, the classical expert planner,
   resumable), then one BC fine-tuning run per budget from the same checkpoint on the
   trajectories of the first N problems (``bc-N.pt``; ``bc_epochs`` passes over them);
4. every model (``pre``, ``apg-N``, ``bc-N``) evaluated on held-out problems of ``cfg.env``
   with each planner of ``cfg.planners`` (default the network alone, ``network``, and
   ``policy``, the network with its projection and homing), every success checked by the
   continuous verifier (``metrics-<model>-<planner>.json`` and ``.records.jsonl``); then
   ``curve.json`` (the rows, and per planner and budget APG against BC paired on the same
   held-out problems, exact McNemar) and ``curve.png``.

Every stage skips what is already on disk, so rerunning the same command resumes.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import asdict, dataclass

from elmp.errors import InputError

CURVE_FORMAT = "elmp.transfer/2"
#: the planners a transfer model is evaluated with (the learned ones: the network alone, the policy)
EVAL_PLANNERS = ("network", "policy")
EVAL_SEEDS = {"cabinet": 9200, "bin": 9300}  # the benchmark sets' seeds (elmp benchmark-sets)


@dataclass
class TransferConfig:
    checkpoint: str  # pre-trained on the training families
    env: str  # the unseen family: cabinet | bin (any family works)
    out: str  # output folder
    budgets: tuple[int, ...] = (64, 128, 256, 512)  # numbers of sampled problems
    batch_size: int = 16  # APG problems per iteration (budgets are rounded up to multiples)
    horizon: int = 69
    apg_lr: float = 1e-4
    # APG target weight / form: w_target 100 held the target against the hinges when fine-tuning
    # the goal-configuration BC model; the APGLossWeights default of 10 let them win
    apg_w_target: float = 100.0
    apg_target_form: str = "squared"
    # APG passes over each budget's problems (1: one run through the stream, snapshotted at each budget)
    apg_passes: float = 1.0
    bc_lr: float = 1e-4
    bc_epochs: float = 4.0
    bc_batch_size: int = 64  # transitions per step (a network trained on whole trajectories: its preset's count)
    planner: str = "rrtconnect"  # expert planner of the BC arm
    planner_time_limit: float = 5.0
    expert_workers: int = 1
    eval_problems: str | None = None  # held-out file; default: sampled at the benchmark set's seed
    n_eval: int = 48
    eval_steps: int = 150
    eval_batch_size: int = 16
    planners: tuple[str, ...] = EVAL_PLANNERS  # how each model is evaluated
    threads: int | None = None
    progress: bool = True
    command: str | None = None

    def __post_init__(self):
        from elmp.problems.sampling import check_env

        check_env(self.env)
        self.budgets = tuple(sorted({int(b) for b in self.budgets}))
        if not self.budgets or self.budgets[0] < 1:
            raise InputError(f"budgets must be positive integers, got {self.budgets}", "budgets")
        for name in ("batch_size", "horizon", "n_eval", "eval_steps", "eval_batch_size", "bc_batch_size"):
            if int(getattr(self, name)) < 1:
                raise InputError(f"must be >= 1, got {getattr(self, name)!r}", name)
        self.planners = tuple(dict.fromkeys(self.planners))
        if not self.planners:
            raise InputError("name at least one planner", "planners")
        for name in self.planners:
            if name not in EVAL_PLANNERS:
                raise InputError(f"expected one of {list(EVAL_PLANNERS)}, got {name!r}", "planners")
        if not float(self.apg_passes) > 0:
            raise InputError(f"must be > 0, got {self.apg_passes!r}", "apg_passes")
        self.apg_passes = float(self.apg_passes)
        self.apg_weights()  # a bad target form is refused here, before anything is written
        if not os.path.exists(self.checkpoint):
            raise InputError(f"{self.checkpoint}: no such file", "checkpoint")

    def apg_weights(self):
        from elmp.training.apg import APGLossWeights

        return APGLossWeights(w_target=self.apg_w_target, target_form=self.apg_target_form)


def _iterations(cfg: TransferConfig, n: int) -> int:
    return -(-n // cfg.batch_size)


def stream_problems(cfg: TransferConfig) -> list:
    """The first max(budgets) problems APG draws for ``cfg.env`` (so both arms see the same ones)."""
    from elmp.training.apg import APGConfig, ProblemStream

    stream = ProblemStream(APGConfig(out=os.path.join(cfg.out, "apg.pt"), envs=(cfg.env,)))
    out = []
    for step in range(_iterations(cfg, cfg.budgets[-1])):
        out.extend(stream.batch(step, cfg.batch_size))
    return out


def eval_problems(cfg: TransferConfig) -> list:
    from elmp.problems.io import load_problems
    from elmp.problems.sampling import sample_problems

    if cfg.eval_problems:
        ps = load_problems(cfg.eval_problems).problems[: cfg.n_eval]
        if not ps:
            raise InputError(f"{cfg.eval_problems} holds no problems", "eval_problems")
        return ps
    return sample_problems(cfg.env, cfg.n_eval, EVAL_SEEDS.get(cfg.env, 9400))


def _apg_arm(cfg: TransferConfig, problems: list, log) -> dict[int, str]:
    from elmp.problems.io import ProblemSet, save_problems
    from elmp.training.apg import APGConfig, train_apg

    paths = {}
    for n in cfg.budgets:
        snap = os.path.join(cfg.out, f"apg-{n}.pt")
        if not os.path.exists(snap):
            t0 = time.perf_counter()
            if cfg.apg_passes == 1.0:  # one run through the stream, snapshotted at each budget
                run, steps, pfile = os.path.join(cfg.out, "apg.pt"), _iterations(cfg, n), None
            else:  # a run of its own per budget, cycling over the budget's problems
                run = os.path.join(cfg.out, f"apg-{n}.run")
                steps = max(1, _iterations(cfg, round(cfg.apg_passes * n)))
                pfile = os.path.join(cfg.out, f"problems-{n}.json")
                if not os.path.exists(pfile):
                    save_problems(ProblemSet(problems[:n]), pfile)
            acfg = APGConfig(out=run, envs=(cfg.env,), horizon=cfg.horizon, problems=pfile,
                             batch_size=cfg.batch_size, max_steps=steps, lr=cfg.apg_lr,
                             weights=cfg.apg_weights(),
                             val_n=0, checkpoint_every=5, threads=cfg.threads, progress=cfg.progress,
                             command=cfg.command)  # fmt: skip
            train_apg(acfg, cfg.checkpoint)
            shutil.copyfile(acfg.out, snap)
            log(
                f"APG at {n} problems ({cfg.apg_passes:g} passes, {acfg.max_steps} iterations): "
                f"{time.perf_counter() - t0:.0f} s"
            )
        paths[n] = snap
    return paths


def _bc_arm(cfg: TransferConfig, problems: list, log) -> dict[int, str]:
    from elmp.data.generate import GenerateConfig, generate
    from elmp.planning.ompl import PlannerConfig
    from elmp.training.bc import BCConfig, train_bc

    expert = os.path.join(cfg.out, "expert.h5")
    t0 = time.perf_counter()
    pc = PlannerConfig(planner=cfg.planner, time_limit=cfg.planner_time_limit)
    s = generate(problems, expert, GenerateConfig(planner=pc, workers=cfg.expert_workers), progress=cfg.progress)
    if s.done:
        log(f"expert data: {s.succeeded}/{s.done} planned in {time.perf_counter() - t0:.0f} s")
    from elmp.policy.checkpoint import load_checkpoint
    from elmp.policy.config import network_kind
    from elmp.policy.presets import get_preset

    pre = load_checkpoint(cfg.checkpoint)  # BC fine-tunes the parent's own network
    parent = {"preset": pre["preset"], "kind": pre["network"]["kind"], "goal_q": bool(pre["network"].get("goal_q"))}
    paths = {}
    for n in cfg.budgets:
        out = os.path.join(cfg.out, f"bc-{n}.pt")
        if not os.path.exists(out):
            import h5py
            import numpy as np

            with h5py.File(expert, "r") as f:
                k = int(np.sum(f["index"][:] < n))
            if k == 0:
                log(f"BC at {n} problems: no expert trajectory among them; skipped")
                continue
            if network_kind(parent["kind"]).context:  # (it trains on whole trajectories per step)
                bs = min(get_preset(parent["preset"]).bc_traj_batch_size, k)
                steps = max(1, round(cfg.bc_epochs * k / bs))
            else:
                bs = min(cfg.bc_batch_size, k * 49)  # 49 transitions per 50-waypoint trajectory
                steps = max(1, round(cfg.bc_epochs * k * 49 / bs))
            t0 = time.perf_counter()
            bcfg = BCConfig(data=expert, out=out + ".run", init=cfg.checkpoint, data_limit=n, max_steps=steps,
                            batch_size=bs, lr=cfg.bc_lr, val_n=0, checkpoint_every=100, threads=cfg.threads,
                            progress=cfg.progress, command=cfg.command, **parent)  # fmt: skip
            train_bc(bcfg)
            os.replace(bcfg.out, out)
            log(f"BC at {n} problems ({k} trajectories, {steps} steps): {time.perf_counter() - t0:.0f} s")
        paths[n] = out
    return paths


def _evaluate(cfg: TransferConfig, name: str, checkpoint: str, problems: list, planner: str, log) -> tuple[dict, list]:
    """Model ``name`` evaluated with ``planner`` on the held-out ``problems`` -> (metrics, records),
    read back from ``out`` when already there."""
    from elmp.evaluation.runner import evaluate, metrics_document, read_records, write_metrics, write_records
    from elmp.planning.registry import get_planner

    path = os.path.join(cfg.out, f"metrics-{name}-{planner}.json")
    rpath = path[: -len(".json")] + ".records.jsonl"
    if os.path.exists(path) and os.path.exists(rpath):
        with open(path) as f:
            return json.load(f), read_records(rpath)
    t0 = time.perf_counter()
    p = get_planner(planner, checkpoint, batch_size=cfg.eval_batch_size, max_steps=cfg.eval_steps, threads=cfg.threads)
    ev = evaluate(problems, p)
    doc = metrics_document(ev, problems_path=cfg.eval_problems)
    errs = sorted(r.position_error_m for r in ev.records if r.position_error_m is not None)
    doc["position_error_m_median"] = errs[len(errs) // 2] if errs else None  # an extra key: progress below 1 cm
    write_records(rpath, ev.records)
    write_metrics(path, doc)
    log(f"evaluated {name} ({planner}): success {doc['success_rate']:.1%} in {time.perf_counter() - t0:.0f} s")
    return doc, ev.records


KEYS = ("success_rate", "env_collision_rate", "self_collision_rate", "position_within_1cm", "position_within_5cm",
        "orientation_within_15deg", "orientation_within_30deg", "position_error_m_median")  # fmt: skip


def _row(doc: dict) -> dict:
    out = {k: doc.get(k) for k in KEYS if k in doc}
    out["n"] = doc.get("n")
    ci = (doc.get("ci95") or {}).get("success_rate")
    if ci is not None:
        out["success_ci95"] = ci
    return out


def plot_curve(curve: dict, path: str) -> None:
    """Success, collisions and median error against the number of problems: one line per arm and
    planner, the pre-trained model's level dotted."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = (("success_rate", "success (%)", 100), ("env_collision_rate", "environment collision (%)", 100),
              ("position_error_m_median", "median final position error (cm)", 100))  # fmt: skip
    colours = {"network": "tab:blue", "policy": "tab:orange"}
    fig, axes = plt.subplots(1, len(panels), figsize=(15, 4.2))
    for ax, (key, title, scale) in zip(axes, panels):
        for pl in curve["planners"]:
            c = colours.get(pl)
            for arm, style in (("apg", "o-"), ("bc", "s--")):
                pts = sorted((int(n), r[key]) for n, r in curve[arm][pl].items() if r.get(key) is not None)
                if pts:
                    ax.plot([n for n, _ in pts], [scale * v for _, v in pts], style, color=c,
                            label=f"{arm.upper()}, {pl}")  # fmt: skip
            if curve["pre"][pl].get(key) is not None:
                ax.axhline(scale * curve["pre"][pl][key], color=c, lw=1, ls=":", label=f"pre-trained, {pl}")
        ax.set_xscale("log", base=2)
        ax.set_xlabel(f"{curve['env']} problems used for fine-tuning")
        ax.set_title(title)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"transfer to {curve['env']} ({curve['n_eval']} held-out problems, continuous verifier)")
    fig.tight_layout()
    from elmp.files import atomic_write

    atomic_write(path, lambda f: fig.savefig(f, dpi=120, format="png"), binary=True)
    plt.close(fig)


def run_transfer(cfg: TransferConfig, log=print) -> dict:
    """Run (or resume) the study; returns the curve document (also in ``out/curve.json``)."""
    from elmp.files import atomic_write_text
    from elmp.problems.io import ProblemSet, save_problems

    os.makedirs(cfg.out, exist_ok=True)
    pfile = os.path.join(cfg.out, "problems.json")
    problems = stream_problems(cfg)
    if not os.path.exists(pfile):
        save_problems(ProblemSet(problems), pfile)
    held = eval_problems(cfg)
    apg = _apg_arm(cfg, problems, log)
    bc = _bc_arm(cfg, problems, log)
    from elmp.evaluation.metrics import paired_comparison

    models = {"pre": cfg.checkpoint, **{f"apg-{n}": p for n, p in apg.items()}, **{f"bc-{n}": p for n, p in bc.items()}}
    done = {(m, pl): _evaluate(cfg, m, path, held, pl, log) for pl in cfg.planners for m, path in models.items()}
    curve = {
        "format": CURVE_FORMAT,
        "env": cfg.env,
        "config": asdict(cfg),
        "n_eval": len(held),
        "planners": list(cfg.planners),
        "pre": {pl: _row(done["pre", pl][0]) for pl in cfg.planners},
        "apg": {pl: {str(n): _row(done[f"apg-{n}", pl][0]) for n in apg} for pl in cfg.planners},
        "bc": {pl: {str(n): _row(done[f"bc-{n}", pl][0]) for n in bc} for pl in cfg.planners},
        # APG against BC on the same held-out problems (a = APG): success and collision-free, paired
        "paired": {pl: {str(n): {k: paired_comparison(done[f"apg-{n}", pl][1], done[f"bc-{n}", pl][1], k)
                                 for k in ("success", "env_collision")}
                        for n in apg if n in bc} for pl in cfg.planners},
    }  # fmt: skip
    atomic_write_text(os.path.join(cfg.out, "curve.json"), json.dumps(curve, indent=1) + "\n")
    plot_curve(curve, os.path.join(cfg.out, "curve.png"))
    return curve
