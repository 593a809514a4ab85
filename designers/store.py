"""The design directory, shared by every designer (Chocolate, EvoStick, PPO).

A design lives in one directory; every file is written atomically (temp file + ``os.replace``)
except the history, which is appended one line per finished iteration::

    meta.json        what is being designed: designer, mission, objective, budget, seed (, config)
    state.pkl        the designer's state after its last finished iteration (pickle)
    history.jsonl    one JSON record per finished iteration (generation, race, ...)
    controller.json  the result, readable by ``designers.base.load_controller``
    controller.txt   the result as text: the AutoMoDe string for a PFSM, else its JSON
    scores.json      the result's scores

Resuming a design = ``load_state()`` and continuing; ``check_meta`` refuses a directory that holds
another design, naming what differs and both ways out.
"""

from __future__ import annotations

import json
import math
import os
import pickle
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from designers.base import ControllerSpec, controller_to_json, save_controller
from swarm_envs.errors import DesignError


def _jsonable(x: Any) -> Any:
    """json.dumps default: numpy scalars and arrays become plain numbers and lists."""
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (set, tuple)):
        return list(x)
    raise TypeError(f"{type(x).__name__} is not JSON serialisable")


def _clean(x: Any) -> Any:
    """NaN and infinities are not JSON: write them as null (readers see 'no value')."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


def to_json(obj: Any, indent: int | None = None) -> str:
    return json.dumps(_clean(json.loads(json.dumps(obj, default=_jsonable))), indent=indent)


class DesignStore:
    """Files of one design in ``out_dir`` (created on the first write)."""

    META = "meta.json"
    STATE = "state.pkl"
    HISTORY = "history.jsonl"
    CONTROLLER = "controller.json"
    CONTROLLER_TXT = "controller.txt"
    SCORES = "scores.json"

    def __init__(self, out_dir: str | Path):
        self.path = Path(out_dir)

    def __repr__(self) -> str:
        return f"DesignStore({str(self.path)!r})"

    # ---- low level -------------------------------------------------------------------------

    def _write_atomic(self, name: str, data: bytes) -> None:
        self.path.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.path, prefix=f".{name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self.path / name)  # readers see the old file or the new one, never half
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise

    def _read_json(self, name: str) -> Any | None:
        p = self.path / name
        if not p.is_file():
            return None
        try:
            return json.loads(p.read_text())
        except json.JSONDecodeError as e:
            raise DesignError(f"{p}: not valid JSON ({e}). Delete or fix it.") from None

    # ---- state -----------------------------------------------------------------------------

    def has_state(self) -> bool:
        return (self.path / self.STATE).is_file()

    def save_state(self, obj: Any) -> None:
        """Pickle the designer's state (after a finished iteration), atomically."""
        self._write_atomic(self.STATE, pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))

    def load_state(self) -> Any | None:
        """The saved state, or None if the directory holds none."""
        p = self.path / self.STATE
        if not p.is_file():
            return None
        try:
            with p.open("rb") as f:
                return pickle.load(f)
        except Exception as e:  # a truncated or foreign file: say which and what to do
            raise DesignError(
                f"{p}: cannot read the saved design state ({type(e).__name__}: {e}). Delete the directory "
                "to start the design again, or resume with the version of the code that wrote it."
            ) from None

    # ---- history ---------------------------------------------------------------------------

    def append_history(self, record: Mapping[str, Any]) -> None:
        """Append one finished iteration's record as a JSON line."""
        self.path.mkdir(parents=True, exist_ok=True)
        with (self.path / self.HISTORY).open("a") as f:
            f.write(to_json(dict(record)) + "\n")
            f.flush()
            os.fsync(f.fileno())

    def history(self) -> list[dict[str, Any]]:
        """The records, oldest first. A torn last line (a crash while appending) is ignored."""
        p = self.path / self.HISTORY
        if not p.is_file():
            return []
        lines = p.read_text().splitlines()
        out = []
        for i, line in enumerate(lines):
            if not line.strip():
                continue
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError as e:
                if i == len(lines) - 1:
                    break
                raise DesignError(f"{p}, line {i + 1}: not valid JSON ({e}). Delete or fix that line.") from None
        return out

    def reset_history(self, records: Iterable[Mapping[str, Any]]) -> None:
        """Replace the history by ``records`` (e.g. the state's own, on resume), atomically."""
        text = "".join(to_json(dict(r)) + "\n" for r in records)
        self._write_atomic(self.HISTORY, text.encode())

    # ---- meta ------------------------------------------------------------------------------

    def write_meta(self, meta: Mapping[str, Any]) -> None:
        self._write_atomic(self.META, (to_json(dict(meta), indent=2) + "\n").encode())

    def read_meta(self) -> dict[str, Any] | None:
        return self._read_json(self.META)

    def check_meta(self, meta: Mapping[str, Any], keys: Sequence[str] | None = None) -> None:
        """Raise DesignError if the saved meta differs from ``meta`` on ``keys`` (default: all of meta's)."""
        saved = self.read_meta()
        if saved is None:
            if self.has_state():
                raise DesignError(
                    f"{self.path} holds a design state but no {self.META}; cannot check it is the design you "
                    "asked for. Choose another directory, or delete this one to start again."
                )
            return
        want = json.loads(to_json(dict(meta)))
        for key in keys if keys is not None else list(want):
            if saved.get(key) != want.get(key):
                raise DesignError(
                    f"Cannot resume {self.path}: its {key} is {saved.get(key)!r}, this call's is {want.get(key)!r}. "
                    f"Pass the same {key} to continue that design, or choose another directory to start a new one."
                )

    # ---- result ----------------------------------------------------------------------------

    def write_result(self, controller_spec: ControllerSpec, scores: Mapping[str, Any]) -> None:
        """controller.json, controller.txt (AutoMoDe string for a PFSM) and scores.json."""
        self.path.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.path, prefix=f".{self.CONTROLLER}.", suffix=".tmp")
        os.close(fd)
        try:
            save_controller(controller_spec, tmp)  # the one writer of controller files
            os.replace(tmp, self.path / self.CONTROLLER)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        if getattr(controller_spec, "family", None) == "pfsm":
            from designers.automode import format_pfsm

            text = format_pfsm(controller_spec)
        else:
            text = to_json(controller_to_json(controller_spec), indent=2)
        self._write_atomic(self.CONTROLLER_TXT, (text + "\n").encode())
        self._write_atomic(self.SCORES, (to_json(dict(scores), indent=2) + "\n").encode())

    def read_scores(self) -> dict[str, Any] | None:
        return self._read_json(self.SCORES)


def open_design(
    out_dir: str | Path | None, meta: Mapping[str, Any], *, resume: bool, keys: Sequence[str] | None = None
) -> tuple[DesignStore | None, Any]:
    """The store of a design and its saved state (None for a new design), for every designer.

    Refuses, naming both ways out, what cannot be what the caller means: ``resume`` without a
    directory, a directory that holds a design without ``resume``, and resuming a design whose
    meta (mission, budget, seed, ... or only ``keys``) differs from ``meta``.
    """
    if out_dir is None:
        if resume:
            raise DesignError("resume=True needs the 'out_dir' of the design to resume; pass out_dir=... .")
        return None, None
    store = DesignStore(out_dir)
    state = store.load_state()
    if state is not None and not resume:
        raise DesignError(
            f"{out_dir} already holds a design. Pass resume=True (--resume) to continue it, or choose another "
            "output directory."
        )
    if resume:
        store.check_meta(meta, keys=keys)
    return store, state
