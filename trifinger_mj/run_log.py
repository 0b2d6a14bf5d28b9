"""What a training run writes as it goes: TensorBoard scalars and texts, per-episode and evaluation CSVs,
console progress, and the console's lines in `train.log` (a sweep job's only record).

On resume every log is cut back to the checkpoint's env step, so the curves continue without a gap and
without duplicated steps; `train.log` keeps every attempt's lines.
"""

from __future__ import annotations

import csv
import io
import sys
import time
from pathlib import Path
from typing import Iterable, Mapping

from torch.utils.tensorboard import SummaryWriter
from torch.utils.tensorboard.summary import hparams

EPISODE_FIELDS = ("env_step", "episode", "stage", "return", "length", "fractional_success",
                  "mean_fractional_success", "success", "wall_time")
EVAL_FIELDS = ("env_step", "stage", "episodes", "return_mean", "return_std", "fractional_success_mean",
               "fractional_success_std", "mean_fractional_success_mean", "mean_fractional_success_std",
               "success_mean", "success_std", "iou_mean", "iou_std")


def kept_rows(path: Path, keep_until: int) -> list[dict[str, str]]:
    """The complete rows of a CSV log up to env step `keep_until`, as a resumed run keeps them; ValueError
    naming the file and the line if it cannot be read as one."""
    try:
        with open(path, newline="") as f:
            text = f.read()
        complete = text[: text.rfind("\n") + 1]  # a crash mid-write leaves the last row cut short
        rows = list(csv.DictReader(io.StringIO(complete)))
    except (UnicodeDecodeError, csv.Error) as err:  # foreign bytes, a NUL byte
        raise ValueError(f"{path} is not a CSV log ({err})") from None
    kept = []
    for line, row in enumerate(rows, start=2):
        step = row.get("env_step")
        if step is None or not step.isdigit():
            raise ValueError(f"{path}, line {line}: env_step is {step!r}, expected an integer (the header reads "
                             f"{','.join(rows[0])[:80]!r})")
        if int(step) <= keep_until:
            kept.append(row)
    return kept


class CsvLog:
    """An append-only CSV with a header, flushed per row; reopening keeps rows up to `keep_until` only."""

    def __init__(self, path: Path, fields: Iterable[str], keep_until: int | None = None) -> None:
        self.fields = tuple(fields)
        kept = kept_rows(path, keep_until) if path.exists() and keep_until is not None else []
        self._file = open(path, "w", newline="")
        self._writer = csv.DictWriter(self._file, self.fields, extrasaction="ignore")
        self._writer.writeheader()
        self._writer.writerows(kept)
        self._file.flush()

    def write(self, row: Mapping[str, object]) -> None:
        self._writer.writerow(row)
        self._file.flush()

    def close(self) -> None:
        self._file.close()


class RunLog:
    def __init__(self, run_dir: Path, total_steps: int, resume_step: int = 0, quiet: bool = False,
                 extra_eval_fields: Iterable[str] = ()) -> None:
        """`extra_eval_fields`: more columns of evaluations.csv, e.g. the grasp task's measures."""
        # Purge only what came after the checkpoint: the points at its own step were logged before it.
        self.tensorboard = SummaryWriter(str(run_dir / "tb"), purge_step=resume_step + 1 if resume_step else None)
        self.episodes = CsvLog(run_dir / "episodes.csv", EPISODE_FIELDS, keep_until=resume_step)
        self.evaluations = CsvLog(run_dir / "evaluations.csv", (*EVAL_FIELDS, *extra_eval_fields), keep_until=resume_step)
        self._text_log = open(run_dir / "train.log", "a")  # every attempt's lines, a failed one's too
        self.total_steps = total_steps
        self.quiet = quiet
        self.console_prefix = ""  # e.g. a population member's seed, where several runs share a console
        self._start_time = time.monotonic()
        self._start_step = resume_step
        self._last_time, self._last_step = self._start_time, resume_step

    def scalars(self, step: int, values: Mapping[str, float]) -> None:
        for tag, value in values.items():
            self.tensorboard.add_scalar(tag, value, step)

    def text(self, tag: str, text: str, step: int = 0) -> None:
        self.tensorboard.add_text(tag, text, step)

    def stage(self, step: int, name: str) -> None:
        """The curriculum stage by name (TensorBoard's text tab), from `step` on."""
        self.text("curriculum/stage_name", f"{name} from env step {step:,}", step)

    def final(self, step: int, settings: dict[str, float | int | str], metrics: dict[str, float]) -> None:
        """The run's settings and final metrics in TensorBoard's hparams tab (in this run's own event file)."""
        writer = self.tensorboard._get_file_writer()
        for summary in hparams(settings, metrics):
            writer.add_summary(summary)
        self.scalars(step, metrics)

    def message(self, text: str, console: bool = True) -> None:
        self._text_log.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} {text}\n")
        self._text_log.flush()
        if console and not self.quiet:
            print(f"{self.console_prefix}{text}", file=sys.stderr, flush=True)

    def progress(self, step: int, stage: str, recent_return: float, recent_success: float) -> float:
        """Print one progress line; returns the env steps/s since the previous line."""
        now = time.monotonic()
        rate = (step - self._last_step) / max(now - self._last_time, 1e-9)
        overall = (step - self._start_step) / max(now - self._start_time, 1e-9)
        eta = (self.total_steps - step) / max(overall, 1e-9)
        self._last_time, self._last_step = now, step
        self.message(
            f"[{100 * step / self.total_steps:5.1f}%] step {step:,}/{self.total_steps:,} | {rate:6.0f} steps/s | "
            f"ETA {_duration(eta)} | stage {stage} | return {recent_return:8.2f} | success {recent_success:.2f}"
        )
        return rate

    def close(self) -> None:
        self.tensorboard.close()
        self.episodes.close()
        self.evaluations.close()
        self._text_log.close()


def _duration(seconds: float) -> str:
    seconds = int(seconds)
    hours, rest = divmod(seconds, 3600)
    return f"{hours}h{rest // 60:02d}m" if hours else f"{rest // 60}m{rest % 60:02d}s"
