"""SAC checkpoints in named parts, so a run can load the whole model, the policy only, or everything.

A file is one plain dict (tensors, numbers, strings, lists, dicts), readable with
``torch.load(path, weights_only=True)``:

    {"format": "trifinger_mj.sac", "version": 1,
     "meta": {"obs_dim", "act_dim", "hidden_sizes", "config", "torch"},
     "parts": {part name: its state}, "extra": whatever plain data the caller passed}

``load`` checks every requested part against the agent before it copies anything (shapes, entry types,
counters, RNG states), so a checkpoint that does not fit or is malformed raises and leaves the agent as it was.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import torch

from trifinger_mj.agent.sac import SAC

FORMAT = "trifinger_mj.sac"
VERSION = 1

NETWORK_PARTS = ("actor", "critic", "critic_target", "log_alpha")
OPTIMIZER_PARTS = ("actor_optimizer", "critic_optimizer", "alpha_optimizer")
PARTS = (*NETWORK_PARTS, *OPTIMIZER_PARTS, "counters", "rng")

WHOLE_MODEL = NETWORK_PARTS  # every network and the temperature: fine-tune from here with fresh optimizers
POLICY_ONLY = ("actor",)  # the critic and temperature start fresh
RESUME = PARTS  # continue a run exactly where it stopped (the replay buffer is saved separately)


@dataclass(frozen=True)
class LoadedCheckpoint:
    parts: tuple[str, ...]  # the parts that were loaded
    meta: dict  # dims, network sizes and config of the agent that saved it
    counters: dict  # {"updates": ..., plus the counters given to save()}
    extra: object  # what save() got as extra


def save(path: str | os.PathLike, agent: SAC, counters: dict[str, int] | None = None, extra: object = None) -> None:
    """Write every part atomically.

    ``counters`` (e.g. {"env_steps": ...}) are stored with the agent's update count; ``extra`` is any
    plain data, such as the run's config. Both must be plain containers so weights_only loading works.
    """
    counters = {"updates": agent.num_updates, **(counters or {})}
    _require_plain(counters, "counters")
    _require_plain(extra, "extra")
    rng = {"torch": torch.get_rng_state()}
    if agent.device.type == "cuda":
        rng["cuda"] = torch.cuda.get_rng_state(agent.device)
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "meta": _meta(agent),
        "parts": {
            "actor": agent.actor.state_dict(),
            "critic": agent.critic.state_dict(),
            "critic_target": agent.critic_target.state_dict(),
            "log_alpha": {"log_alpha": agent.log_alpha.detach()},
            "actor_optimizer": agent.actor_optimizer.state_dict(),
            "critic_optimizer": agent.critic_optimizer.state_dict(),
            "alpha_optimizer": agent.alpha_optimizer.state_dict(),
            "counters": counters,
            "rng": rng,
        },
        "extra": extra,
    }
    _write(path, payload)


def load(path: str | os.PathLike, agent: SAC, parts: Iterable[str] = WHOLE_MODEL) -> LoadedCheckpoint:
    """Copy the named parts into ``agent``; the parts not named keep their current values.

    Loading "critic" without "critic_target" resets the target to the loaded critic, as at construction.
    Optimizer parts bring Adam's moments and step counts; the learning rate and other settings stay the
    agent's own. Raises ValueError, touching nothing, if the file, a part name or a part's shapes are wrong.
    """
    parts = tuple(parts)
    unknown = [p for p in parts if p not in PARTS]
    if unknown:
        raise ValueError(f"unknown checkpoint part(s) {unknown}; the parts are {list(PARTS)}")
    data = _read(path)
    missing = [p for p in parts if p not in data["parts"]]
    if missing:
        raise ValueError(f"{path} has no part(s) {missing}; it has {list(data['parts'])}")

    where = f"{path} (saved with {_describe(data['meta'])}; this agent has {_describe(_meta(agent))})"
    saved = data["parts"]
    for part in parts:
        try:
            if part in NETWORK_PARTS:
                _check_tensors(part, saved[part], _network_state(agent, part), where)
            elif part in OPTIMIZER_PARTS:
                _check_optimizer(part, saved[part], getattr(agent, part), where)
            elif part == "counters":
                _check_counters(saved[part], where)
            else:
                _check_rng(saved[part], agent, where)
        except (KeyError, TypeError, AttributeError, IndexError, RuntimeError) as err:  # a malformed entry
            raise ValueError(f"checkpoint part {part!r} is malformed ({type(err).__name__}: {err}); {where}") from err

    with torch.no_grad():
        for part in parts:
            if part in NETWORK_PARTS:
                for name, tensor in _network_state(agent, part).items():
                    tensor.copy_(saved[part][name])
            elif part in OPTIMIZER_PARTS:
                optimizer = getattr(agent, part)
                state = dict(saved[part])
                # The file's moments with this agent's hyperparameters (lr, fused, capturable, ...).
                state["param_groups"] = [
                    {**group, **{k: v for k, v in own.items() if k != "params"}}
                    for group, own in zip(state["param_groups"], optimizer.state_dict()["param_groups"])
                ]
                optimizer.load_state_dict(state)
        if "critic" in parts and "critic_target" not in parts:
            agent.critic_target.load_state_dict(agent.critic.state_dict())
    if "counters" in parts:
        agent.num_updates = int(saved["counters"]["updates"])
    if "rng" in parts:
        torch.set_rng_state(saved["rng"]["torch"])
        if agent.device.type == "cuda" and "cuda" in saved["rng"]:
            torch.cuda.set_rng_state(saved["rng"]["cuda"], agent.device)
    agent.discard_graph()  # a captured update would still point at the replaced optimizer state
    return LoadedCheckpoint(parts, data["meta"], dict(saved.get("counters", {})), data["extra"])


def save_parts(source: str | os.PathLike, path: str | os.PathLike, parts: Iterable[str] = WHOLE_MODEL,
               extra: dict | None = None) -> None:
    """Write a copy of checkpoint `source` that holds only `parts` and its counters (atomically): what a
    transfer loads, without the optimizer state a resumed run needs (about half the file). ``extra``, if
    given, replaces the source's extra record."""
    parts = tuple(parts)
    data = _read(source)
    missing = [p for p in parts if p not in data["parts"]]
    if missing:
        raise ValueError(f"{source} has no part(s) {missing}; it has {list(data['parts'])}")
    keep = {p: data["parts"][p] for p in (*parts, "counters") if p in data["parts"]}
    _write(path, {**data, "parts": keep, **({"extra": extra} if extra is not None else {})})


def _write(path: str | os.PathLike, payload: dict) -> None:
    """torch.save to a temporary file in the same folder, then a rename: a reader never sees half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(payload, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def read_extra(path: str | os.PathLike) -> object:
    """What save() got as ``extra`` (e.g. a run's config), without an agent to load into."""
    return _read(path)["extra"]


def saved_config(path: str | os.PathLike) -> dict:
    """The agent settings (SACConfig.to_dict) a checkpoint was saved with."""
    return dict(_read(path)["meta"].get("config") or {})


def _read(path: str | os.PathLike) -> dict:
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise
    except Exception as err:  # torch raises several types for a truncated or foreign file
        raise ValueError(f"{path} is not a readable checkpoint: {type(err).__name__}: {err}") from err
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ValueError(f"{path} is not a {FORMAT} checkpoint (no 'format': {FORMAT!r} entry)")
    if data.get("version") != VERSION:
        raise ValueError(f"{path} has checkpoint version {data.get('version')!r}; this code reads {VERSION}")
    for key in ("meta", "parts"):
        if not isinstance(data.get(key), dict):
            raise ValueError(f"{path} is a damaged {FORMAT} checkpoint: its {key!r} entry is not a dict")
    return data


def _meta(agent: SAC) -> dict:
    return {
        "obs_dim": agent.obs_dim,
        "act_dim": agent.act_dim,
        "hidden_sizes": list(agent.config.hidden_sizes),
        "config": agent.config.to_dict(),
        "torch": str(torch.__version__),  # TorchVersion is not a plain str for weights_only
    }


def _describe(meta: dict) -> str:
    sizes = ", ".join(f"{key}={meta.get(key, '?')}" for key in ("obs_dim", "act_dim", "hidden_sizes"))
    layer_norm = (meta.get("config") or {}).get("critic_layer_norm")
    return sizes + ("" if layer_norm is None else f", critic_layer_norm={layer_norm}")


def _network_state(agent: SAC, part: str) -> dict[str, torch.Tensor]:
    """The agent's live tensors for a network part, keyed as in the file."""
    if part == "log_alpha":
        return {"log_alpha": agent.log_alpha}
    module = getattr(agent, part)
    return dict(module.state_dict(keep_vars=True))


def _check_tensors(part: str, saved: dict, own: dict[str, torch.Tensor], where: str) -> None:
    if not isinstance(saved, dict):
        raise TypeError(f"a {type(saved).__name__} where a dict of tensors belongs")
    if set(saved) != set(own):
        raise ValueError(
            f"checkpoint part {part!r} does not fit: entries {sorted(set(saved) - set(own))} are only in "
            f"the file, {sorted(set(own) - set(saved))} only in the agent; {where}"
        )
    for name, tensor in own.items():
        if not isinstance(saved[name], torch.Tensor):
            raise TypeError(f"{name} is a {type(saved[name]).__name__}, not a tensor")
        if tuple(saved[name].shape) != tuple(tensor.shape):
            raise ValueError(
                f"checkpoint part {part!r} does not fit: {name} has shape {list(saved[name].shape)} in the "
                f"file but {list(tensor.shape)} in the agent; {where}"
            )


def _check_optimizer(part: str, saved: dict, optimizer: torch.optim.Optimizer, where: str) -> None:
    shapes = [tuple(p.shape) for group in optimizer.param_groups for p in group["params"]]
    saved_counts = [len(group["params"]) for group in saved["param_groups"]]
    own_counts = [len(group["params"]) for group in optimizer.param_groups]
    if saved_counts != own_counts:
        raise ValueError(
            f"checkpoint part {part!r} does not fit: parameter groups of sizes {saved_counts} in the file, "
            f"{own_counts} in the agent; {where}"
        )
    for index, entries in saved["state"].items():
        if not 0 <= index < len(shapes):
            raise ValueError(
                f"checkpoint part {part!r} does not fit: state for parameter {index}, but the agent's "
                f"optimizer has {len(shapes)} parameters; {where}"
            )
        for key, value in entries.items():
            if not isinstance(value, torch.Tensor):
                raise TypeError(f"{key} of parameter {index} is a {type(value).__name__}, not a tensor")
            if key != "step" and tuple(value.shape) != shapes[index]:
                raise ValueError(
                    f"checkpoint part {part!r} does not fit: {key} of parameter {index} has shape "
                    f"{list(value.shape)} in the file but {list(shapes[index])} in the agent; {where}"
                )


def _check_counters(saved: dict, where: str) -> None:
    updates = saved["updates"]
    if type(updates) is not int or updates < 0:
        raise ValueError(f"checkpoint part 'counters' holds updates={updates!r}, not a count; {where}")


def _check_rng(saved: dict, agent: SAC, where: str) -> None:
    """Try the states on scratch generators: torch rejects a bad state only when it is set."""
    torch.Generator().set_state(saved["torch"])
    if agent.device.type == "cuda" and "cuda" in saved:
        own = torch.cuda.get_rng_state(agent.device)
        if saved["cuda"].dtype != own.dtype or saved["cuda"].shape != own.shape:
            raise ValueError(
                f"checkpoint part 'rng' holds a CUDA state of {saved['cuda'].dtype} {list(saved['cuda'].shape)}; "
                f"this device's is {own.dtype} {list(own.shape)}; {where}"
            )


def _require_plain(value: object, where: str) -> None:
    """Only what torch.load(weights_only=True) reads back: builtins, containers of them and tensors."""
    # Exact types: numpy scalars subclass float but are not plain.
    if value is None or type(value) in (bool, int, float, str) or isinstance(value, torch.Tensor):
        return
    if isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            _require_plain(item, f"{where}[{i}]")
        return
    if isinstance(value, dict):
        for key, item in value.items():
            if type(key) not in (str, int):
                raise TypeError(f"checkpoint {where} has a key {key!r} of type {type(key).__name__}; use str or int")
            _require_plain(item, f"{where}[{key!r}]")
        return
    raise TypeError(
        f"checkpoint {where} holds a {type(value).__module__}.{type(value).__name__}; store plain "
        "containers (dict, list, str, numbers, tensors) so torch.load(weights_only=True) can read it"
    )
