"""Does fine-tuning keep what it loads? Each transfer variant fine-tunes one source agent, on its own task and
on the paper's three, with several seeds, and is measured against the source's zero-shot level there.

    python -m trifinger_mj.bench finetune --source RUN_DIR [--tasks fixed,size,goal,mass]
        [--variants paper,optimizer,replay,...] [--seeds 3] [--steps 20000] [--eval-every 2500] [--jobs 2]
        [--out runs/finetune] [--results results/finetune] [--figure docs/images/finetune_sanity.png]
        [--report-only]

Every (task, variant) is one training command (a population of --seeds members, one thread), run --jobs
at a time; rerunning resumes or skips what is done. Each run first evaluates the loaded agent on 100 episodes
of the target task before any update (its zero-shot level, transfer.zero_shot_episodes). The measure is the
issue's: the training episodes' final fractional success in 2.5 k-step bins, averaged over seeds, and the
lowest bin after the first one (which holds the first 2 k steps) against 0.8 x the zero-shot level; and the
deterministic evaluations every --eval-every steps (30 episodes), the lowest of them against the same level. The table, the curves (curves.csv) and a
figure come out; docs/transfer.md has the results and this command.
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from trifinger_mj.agent.checkpoint import saved_config
from trifinger_mj.bench import choices
from trifinger_mj.lifetime import child_env
from trifinger_mj.transfer import resolve_source

BIN_STEPS = 2500
KEEP_RATIO = 0.8  # the lowest bin after the first must stay above this fraction of the zero-shot level
LATE_FRACTION = 0.4  # the late evaluations: those in the last 40 % of the run, as the study's late window

# The small study's shared settings (conf/study/small.yaml), with the learning rate of its first 20 k steps
# of 150 k (1e-3 falling toward 1e-4): lr_final = 1e-3 - 0.9e-3 x 20 / 150 at --steps 20000 (see main).
# Deterministic evaluations every bin, on 30 episodes: competence without the exploration noise that the
# training episodes carry. The replay buffer is checkpointed (about 75 MB a seed at 150 k) so that a bench
# stopped and rerun resumes its runs exactly: without it a resumed fine-tune falls as an extended run does.
SHARED = ["task.env.max_target_step=0.03", "eval.episodes=30", "torch_threads=1", "save_replay=true", "quiet=true"]
SOURCE_LR = 0.001  # the learning rate a variant starts from unless it names its own
TASKS = {
    "fixed": ["+experiment=small/pretrain_fixed"],  # the source's own task
    "size": ["+experiment=small/baseline", "task=size", "task.stages.advanced=size_advanced_text"],
    "goal": ["+experiment=small/baseline", "task=goal"],
    "mass": ["+experiment=small/baseline", "task=mass"],
}
VARIANTS = {  # name: (what it is, its overrides); "lr=X" in the overrides sets the starting learning rate
    # Each builds on the paper's pipeline (transfer=whole_paper / policy_paper: every extra off), so that a
    # variant means the same whatever transfer=whole and transfer=policy default to.
    "paper": ("whole-model, the paper's SB3 pipeline: fresh Adam, empty buffer", ["transfer=whole_paper"]),
    "optimizer": ("whole-model with the source's Adam state", ["transfer=whole_paper", "transfer.optimizer=true"]),
    "replay": ("whole-model, the source's buffer sampled 50/50 beside the new data",
               ["transfer=whole_paper", "transfer.replay=true"]),
    "replay_uniform": ("whole-model, the source's buffer in the same pool as the new data",
                       ["transfer=whole_paper", "transfer.replay=true", "transfer.replay_fraction=null"]),
    "warmup": ("whole-model, 5 k steps of critic warm-up (actor frozen)",
               ["transfer=whole_paper", "transfer.critic_warmup=5000"]),
    "replay_warmup": ("whole-model, the source's buffer 50/50 and 5 k steps of critic warm-up",
                      ["transfer=whole_paper", "transfer.replay=true", "transfer.critic_warmup=5000"]),
    "replay_lr": ("whole-model, the source's buffer 50/50, the learning rate where the source ended (5.5e-4)",
                  ["transfer=whole_paper", "transfer.replay=true", "lr=0.00055"]),
    "replay_warmup_lr": ("whole-model, the source's buffer 50/50, 5 k steps of critic warm-up, lr 5.5e-4",
                         ["transfer=whole_paper", "transfer.replay=true", "transfer.critic_warmup=5000", "lr=0.00055"]),
    "replay_warmup_anchor": ("whole-model as replay_warmup, the released actor held near the loaded one by a KL "
                             "term (weight 1 x mean|Q|) falling to 0.1 over 10 k env steps and held there: transfer=whole",
                             ["transfer=whole_paper", "transfer.replay=true", "transfer.critic_warmup=5000",
                              "transfer.actor_anchor=1.0", "transfer.anchor_steps=10000", "transfer.anchor_final=0.1"]),
    "replay_warmup_anchor_low": ("whole-model as replay_warmup_anchor with the anchor's weight held at 0.03",
                                 ["transfer=whole_paper", "transfer.replay=true", "transfer.critic_warmup=5000",
                                  "transfer.actor_anchor=1.0", "transfer.anchor_steps=10000",
                                  "transfer.anchor_final=0.03"]),
    "replay_warmup_anchor_fade": ("whole-model as replay_warmup_anchor, the anchor's 0.1 then fading to 0 over the "
                                  "next 90 k env steps (let go at about 105 k)",
                                  ["transfer=whole_paper", "transfer.replay=true", "transfer.critic_warmup=5000",
                                   "transfer.actor_anchor=1.0", "transfer.anchor_steps=10000",
                                   "transfer.anchor_final=0.1", "transfer.anchor_fade_steps=90000"]),
    "replay_warmup_anchor_fade_hold": ("whole-model as replay_warmup_anchor_fade, the temperature held while the "
                                       "anchor holds (it fell to 1e-16 under it) and learned again once it lets go",
                                       ["transfer=whole_paper", "transfer.replay=true", "transfer.critic_warmup=5000",
                                        "transfer.actor_anchor=1.0", "transfer.anchor_steps=10000",
                                        "transfer.anchor_final=0.1", "transfer.anchor_fade_steps=90000",
                                        "transfer.anchor_holds_temperature=true"]),
    "replay_pretrain": ("whole-model, 10 k critic-only updates at once, the source's buffer 50/50",
                        ["transfer=whole_paper", "transfer.critic_pretrain=10000", "transfer.replay=true"]),
    "policy_paper": ("policy-only, the paper's: fresh critic and temperature", ["transfer=policy_paper"]),
    "policy_warmup": ("policy-only, 5 k steps of critic warm-up (actor frozen)",
                      ["transfer=policy_paper", "transfer.critic_warmup=5000"]),
    "policy_replay": ("policy-only, critic warm-up, the source's temperature and buffer 50/50",
                      ["transfer=policy_paper", "transfer.critic_warmup=5000", "transfer.temperature=source",
                       "transfer.replay=true"]),
    "policy_pretrain": ("policy-only, 20 k critic-only updates at once on the source's buffer, its temperature, "
                        "the buffer 50/50",
                        ["transfer=policy_paper", "transfer.critic_pretrain=20000", "transfer.temperature=source",
                         "transfer.replay=true"]),
    "policy_pretrain_warmup": ("policy-only as policy_pretrain, then 10 k env steps of critic-only updates on the "
                               "loaded policy's own data before the actor moves",
                               ["transfer=policy_paper", "transfer.critic_pretrain=20000", "transfer.temperature=source",
                                "transfer.replay=true", "transfer.critic_warmup=10000"]),
    "policy_anchor": ("policy-only as policy_pretrain, the released actor held near the loaded one by a KL term "
                      "(weight 1 x mean|Q|) falling to 0 over 10 k env steps",
                      ["transfer=policy_paper", "transfer.critic_pretrain=20000", "transfer.temperature=source",
                       "transfer.replay=true", "transfer.actor_anchor=1.0", "transfer.anchor_steps=10000"]),
    "policy_anchor_floor": ("policy-only as policy_anchor, the anchor's weight falling from 1 to 0.1 over 10 k env "
                            "steps and held there: transfer=policy",
                            ["transfer=policy_paper", "transfer.critic_pretrain=20000", "transfer.temperature=source",
                             "transfer.replay=true", "transfer.actor_anchor=1.0", "transfer.anchor_steps=10000",
                             "transfer.anchor_final=0.1"]),
    "policy_anchor_low": ("policy-only as policy_anchor_floor with the anchor's weight held at 0.03",
                          ["transfer=policy_paper", "transfer.critic_pretrain=20000", "transfer.temperature=source",
                           "transfer.replay=true", "transfer.actor_anchor=1.0", "transfer.anchor_steps=10000",
                           "transfer.anchor_final=0.03"]),
    "policy_anchor_fade_hold": ("policy-only as policy_anchor_floor, the floor fading to 0 over the next 90 k env "
                                "steps, the temperature held while anchored",
                                ["transfer=policy_paper", "transfer.critic_pretrain=20000", "transfer.temperature=source",
                                 "transfer.replay=true", "transfer.actor_anchor=1.0", "transfer.anchor_steps=10000",
                                 "transfer.anchor_final=0.1", "transfer.anchor_fade_steps=90000",
                                 "transfer.anchor_holds_temperature=true"]),
    "policy_layer_norm_fade_hold": ("policy-only as policy_anchor_fade_hold with a layer-normalised fresh critic "
                                    "(RLPD's remedy for a critic the actor exploits off its data)",
                                    ["transfer=policy_paper", "transfer.critic_pretrain=20000",
                                     "transfer.temperature=source", "transfer.replay=true", "transfer.actor_anchor=1.0",
                                     "transfer.anchor_steps=10000", "transfer.anchor_final=0.1",
                                     "transfer.anchor_fade_steps=90000", "transfer.anchor_holds_temperature=true",
                                     "agent.critic_layer_norm=true"]),
    "policy_layer_norm_fade": ("policy-only as policy_layer_norm_fade_hold with the temperature learned throughout "
                               "(is the held temperature what lifts the entropy as the anchor fades?)",
                               ["transfer=policy_paper", "transfer.critic_pretrain=20000",
                                "transfer.temperature=source", "transfer.replay=true", "transfer.actor_anchor=1.0",
                                "transfer.anchor_steps=10000", "transfer.anchor_final=0.1",
                                "transfer.anchor_fade_steps=90000", "agent.critic_layer_norm=true"]),
    "policy_layer_norm_floor": ("policy-only as policy_anchor_floor (transfer=policy) with a layer-normalised fresh "
                                "critic: layer norm without the fade",
                                ["transfer=policy_paper", "transfer.critic_pretrain=20000", "transfer.temperature=source",
                                 "transfer.replay=true", "transfer.actor_anchor=1.0", "transfer.anchor_steps=10000",
                                 "transfer.anchor_final=0.1", "agent.critic_layer_norm=true"]),
    "policy_pretrain_fresh": ("policy-only, 20 k critic-only updates at once on the source's buffer, "
                              "the buffer 50/50, a fresh temperature",
                              ["transfer=policy_paper", "transfer.critic_pretrain=20000", "transfer.replay=true"]),
}


def run_folder(out: Path, task: str, variant: str) -> Path:
    return out / task / variant


def command(source: Path, out: Path, task: str, variant: str, seeds: int, steps: int, eval_every: int,
            source_layer_norm: bool = False) -> list[str]:
    """The variant's training command; its critic is layer-normalised as the source's (``source_layer_norm``)
    unless the variant names its own: a whole model loads that critic, and a variant then means the same
    learner whatever cpu_fast's default is (layer norm since 2026-12-24)."""
    overrides = [o for o in VARIANTS[variant][1] if not o.startswith("lr=")]
    if not any(o.startswith("agent.critic_layer_norm=") for o in overrides):
        overrides.append(f"agent.critic_layer_norm={str(source_layer_norm).lower()}")
    lr = next((float(o[3:]) for o in VARIANTS[variant][1] if o.startswith("lr=")), SOURCE_LR)
    # The study's schedule, falling linearly to lr / 10 over 150 k steps: its first `steps` of them.
    lr_final = lr * (1 - 0.9 * steps / 150_000)
    return [sys.executable, "-m", "trifinger_mj.train", *SHARED, f"eval.every={eval_every}", *TASKS[task], *overrides,
            f"agent.lr={lr:.6g}", f"agent.lr_final={lr_final:.6g}", f"total_steps={steps}", f"population={seeds}", "seed=0",
            f'transfer.source="{source}"', f"out_dir={run_folder(out, task, variant)}"]


def seed_folders(out: Path, task: str, variant: str) -> list[Path]:
    """The seed folders of a variant's one condition folder; two of them are an older definition's runs."""
    conditions = sorted(p for p in run_folder(out, task, variant).glob("*") if p.is_dir())
    if len(conditions) > 1:
        raise SystemExit(f"{run_folder(out, task, variant)} holds {len(conditions)} condition folders, runs of "
                         "different definitions of this variant: keep one (move the others away)")
    return sorted(conditions[0].glob("seed=*"), key=lambda p: int(p.name.split("=")[1])) if conditions else []


def binned(episodes_csv: Path, steps: int) -> list[float]:
    """Mean final fractional success of the training episodes ending in each BIN_STEPS bin."""
    with episodes_csv.open() as f:
        rows = [(int(r["env_step"]), float(r["fractional_success"])) for r in csv.DictReader(f)]
    bins = []
    for start in range(0, steps, BIN_STEPS):
        values = [v for step, v in rows if start < step <= start + BIN_STEPS]
        bins.append(float(np.mean(values)) if values else float("nan"))
    return bins


def measure(out: Path, task: str, variant: str, steps: int) -> dict | None:
    """One (task, variant)'s numbers from its finished seeds, or None when none has finished."""
    curves, evals, eval_steps, zero_shot, final = [], [], [], [], []
    for folder in seed_folders(out, task, variant):
        summary_path = folder / "summary.json"
        if not summary_path.exists():
            continue
        summary = json.loads(summary_path.read_text())
        curves.append(binned(folder / "episodes.csv", steps))
        with (folder / "evaluations.csv").open() as f:  # the first row is the zero-shot one, at env step 0
            rows = list(csv.DictReader(f))[1:]
        evals.append([float(r["fractional_success_mean"]) for r in rows])
        steps_here = [int(r["env_step"]) for r in rows]
        if eval_steps and steps_here != eval_steps:
            raise SystemExit(f"{folder} evaluated at other env steps than the seeds before it: runs of different "
                             "--eval-every in one condition folder")
        eval_steps = steps_here
        zero_shot.append(summary["transfer"]["zero_shot"]["fractional_success_mean"])
        final.append(summary["final_eval"]["fractional_success_mean"])
    if not curves:
        return None
    mean_curve = np.nanmean(np.array(curves), axis=0)
    mean_evals = np.mean(np.array(evals), axis=0)
    level = float(np.mean(zero_shot))
    lowest = float(np.nanmin(mean_curve[1:]))
    lowest_eval = float(np.min(mean_evals))  # every evaluation is after the first 2 k steps
    # Where the agent ends up, less noisy than the last evaluation: each seed's evaluations over the last 40 %.
    late = [float(np.mean([v for step, v in zip(eval_steps, e) if step > (1 - LATE_FRACTION) * steps])) for e in evals]
    return {"task": task, "variant": variant, "seeds": len(curves), "zero_shot": level,
            "first_bin": float(mean_curve[0]), "lowest_bin": lowest,
            "lowest_ratio": lowest / level if level > 0 else float("nan"),
            "keeps": bool(lowest >= KEEP_RATIO * level), "final_curve": float(mean_curve[-1]),
            "lowest_eval": lowest_eval, "lowest_eval_ratio": lowest_eval / level if level > 0 else float("nan"),
            "keeps_eval": bool(lowest_eval >= KEEP_RATIO * level),
            "final_eval": float(np.mean(final)), "finals": final, "late_eval": float(np.mean(late)), "late_evals": late,
            "curve": mean_curve.tolist(), "curves": curves,
            "eval_curve": mean_evals.tolist(), "evals": evals, "eval_steps": eval_steps}


def write_results(results: list[dict], folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    columns = ["task", "variant", "seeds", "zero_shot", "first_bin", "lowest_bin", "lowest_ratio", "keeps",
               "final_curve", "lowest_eval", "lowest_eval_ratio", "keeps_eval", "late_eval", "final_eval"]
    with (folder / "summary.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, columns)
        writer.writeheader()
        for r in results:
            writer.writerow({k: (f"{r[k]:.4f}" if isinstance(r[k], float) else r[k]) for k in columns})
    with (folder / "curves.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["task", "variant", "seed", "env_step", "training_episodes", "evaluation"])
        for r in results:  # a bin's evaluation where one ended with it, else blank
            for seed, (curve, evals) in enumerate(zip(r["curves"], r["evals"])):
                by_step = dict(zip(r["eval_steps"], evals))
                for b, value in enumerate(curve):
                    step = (b + 1) * BIN_STEPS
                    evaluation = f"{by_step[step]:.4f}" if step in by_step else ""
                    writer.writerow([r["task"], r["variant"], seed, step, f"{value:.4f}", evaluation])


def table(results: list[dict]) -> str:
    lines = ["| task | variant | seeds | zero-shot | training: first bin, lowest after it (x zero-shot), last "
             "| evaluation: lowest (x zero-shot), last 40 % (seeds), last | keeps (training / evaluation) |",
             "|---|---|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {r['task']} | {r['variant']} | {r['seeds']} | {r['zero_shot']:.2f} | {r['first_bin']:.2f}, "
                     f"{r['lowest_bin']:.2f} ({r['lowest_ratio']:.2f}), {r['final_curve']:.2f} | {r['lowest_eval']:.2f} "
                     f"({r['lowest_eval_ratio']:.2f}), {r['late_eval']:.2f} ({' / '.join(f'{v:.2f}' for v in r['late_evals'])}), "
                     f"{r['final_eval']:.2f} | {'yes' if r['keeps'] else 'no'} / "
                     f"{'yes' if r['keeps_eval'] else 'no'} |")
    return "\n".join(lines)


# The figure draws these (where run): the paper's pipelines and the settings that came out of the table.
FIGURE_VARIANTS = ("paper", "replay", "warmup", "replay_warmup", "replay_warmup_lr", "policy_paper", "policy_pretrain")


def figure(results: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    results = [r for r in results if r["variant"] in FIGURE_VARIANTS] or results
    tasks = list(dict.fromkeys(r["task"] for r in results))
    fig, axes = plt.subplots(2, len(tasks), figsize=(4.2 * len(tasks), 6.6), squeeze=False, sharey=True)
    colours = {name: f"C{i % 10}" for i, name in enumerate(dict.fromkeys(r["variant"] for r in results))}
    for column, task in enumerate(tasks):
        for r in (r for r in results if r["task"] == task):
            bins_x = (np.arange(len(r["curve"])) + 1) * BIN_STEPS / 1000
            evals_x = np.array(r["eval_steps"]) / 1000
            for row, x, curve in ((0, bins_x, r["curve"]), (1, evals_x, r["eval_curve"])):
                ax = axes[row][column]
                # Step 0 is the zero-shot level: the loaded agent before any update.
                ax.plot([0, *x], [r["zero_shot"], *curve], marker="o", ms=3, color=colours[r["variant"]],
                        label=r["variant"])
        zero_shot = next(r["zero_shot"] for r in results if r["task"] == task)
        for row in (0, 1):
            axes[row][column].axhline(KEEP_RATIO * zero_shot, color="k", ls=":", lw=0.8)
            axes[row][column].grid(alpha=0.3)
        axes[0][column].set_title(f"{task}: fine-tuned from the fixed push")
        axes[1][column].set_xlabel("env steps (k)")
    axes[0][0].set_ylabel("training episodes\n(2.5 k bins)")
    axes[1][0].set_ylabel("deterministic evaluation\n(30 episodes)")
    sep = "; " if len(tasks) > 1 else "\n"  # one column is too narrow for the line
    fig.suptitle(f"fractional success, mean of seeds{sep}step 0: the zero-shot level; dotted: 0.8 x zero-shot", fontsize=9)
    legend = {}  # every variant once, whichever task it ran on
    for ax in axes[0]:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            legend.setdefault(label, handle)
    axes[0][0].legend(list(legend.values()), list(legend), fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_all(jobs: list[tuple[str, str, list[str]]], parallel: int, logs: Path) -> None:
    """The training commands, `parallel` at a time, with a line as each starts and ends."""
    logs.mkdir(parents=True, exist_ok=True)
    pending, running = list(jobs), []
    while pending or running:
        while pending and len(running) < parallel:
            task, variant, cmd = pending.pop(0)
            log = (logs / f"{task}_{variant}.log").open("a")
            # child_env: the run checkpoints and stops when this process dies, whatever killed it
            process = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=child_env())
            running.append((task, variant, process, time.monotonic()))
            print(f"started  {task}/{variant} ({len(pending)} waiting); log {logs / f'{task}_{variant}.log'}", flush=True)
        time.sleep(2)
        for entry in list(running):
            task, variant, process, started = entry
            if process.poll() is not None:
                running.remove(entry)
                status = "finished" if process.returncode == 0 else f"FAILED (exit {process.returncode})"
                print(f"{status} {task}/{variant} in {(time.monotonic() - started) / 60:.1f} min", flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m trifinger_mj.bench finetune", description=__doc__.split("\n")[0])
    parser.add_argument("--source", required=True, type=Path, help="the source run directory (or checkpoint)")
    parser.add_argument("--tasks", default="fixed,size,goal,mass")
    parser.add_argument("--variants", default=",".join(VARIANTS))
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--eval-every", type=int, default=BIN_STEPS,
                        help="env steps between evaluations (they run at the first episode end past each multiple)")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("runs/finetune"))
    parser.add_argument("--results", type=Path, default=Path("results/finetune"))
    parser.add_argument("--figure", type=Path, default=Path("docs/images/finetune_sanity.png"))
    parser.add_argument("--report-only", action="store_true", help="measure what has finished, train nothing")
    args = parser.parse_args(argv)
    tasks, variants = choices(parser, "task", args.tasks, TASKS), choices(parser, "variant", args.variants, VARIANTS)
    if not args.source.exists():
        parser.error(f"--source {str(args.source)!r} does not exist")
    if args.steps % BIN_STEPS or args.steps < 2 * BIN_STEPS:
        parser.error(f"--steps={args.steps} must be a multiple of {BIN_STEPS} and at least {2 * BIN_STEPS}")
    if args.eval_every <= 0 or args.steps % args.eval_every:
        parser.error(f"--eval-every={args.eval_every} must be a positive divisor of --steps={args.steps}")
    if not args.report_only:
        try:
            layer_norm = bool(saved_config(resolve_source(args.source)).get("critic_layer_norm", False))
        except ValueError as err:
            parser.error(str(err))
        jobs = [(t, v, command(args.source.resolve(), args.out, t, v, args.seeds, args.steps, args.eval_every,
                               layer_norm)) for t in tasks for v in variants]
        run_all(jobs, args.jobs, args.out / "logs")
    results = [r for t in tasks for v in variants if (r := measure(args.out, t, v, args.steps)) is not None]
    if not results:
        print("nothing has finished yet", file=sys.stderr)
        return 1
    write_results(results, args.results)
    figure(results, args.figure)
    print(table(results))
    print(f"\nresults in {args.results}/ (summary.csv, curves.csv); figure {args.figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
