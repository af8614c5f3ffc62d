"""Reading a jcmm-viz recording back: its properties, its runs and their lossless estimates.

What ``jcmm-viz inspect`` and ``jcmm-viz replay`` read. This module imports Rerun's reader,
pyarrow and numpy, never the tracker, so inspecting a recording loads no filter, likelihood
or numba. The names the recorder writes under (properties, the lossless estimate column) are
declared here and imported by :mod:`jcmm_viz.recording`, so writer and reader cannot drift.

Only the entities asked for are read: a recording with a footer (every recording jcmm-viz
writes) is opened lazily, so inspecting a 400 MiB recording reads its properties and a few
small series, not its particles or video. A file without a footer (an older or a copied
stream) is scanned whole.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from jcmm_viz.errors import JcmmError

__all__ = [
    "APPLICATION_ID",
    "CLIP_PROPERTY",
    "COMPONENTS_ARCHETYPE",
    "RecordedView",
    "ESTIMATE_ARCHETYPE",
    "ESTIMATE_F64",
    "HUMANEVA_SCHEMA",
    "LIST_FIELDS",
    "RecordingReadError",
    "RecordedFile",
    "RecordedRun",
    "estimate_column",
    "path_part",
    "frame_ranges",
    "open_recording",
    "result_property",
    "tracker_property",
]

APPLICATION_ID = "jcmm_viz"
#: The lossless estimate: on ``<root>world/estimate``, per frame the event's ``(K, 3)``
#: float64 estimate, row-major, as a list of 3K float64 (``Estimate:xyz_f64``). The
#: ``Points3D`` positions beside it are float32, which are not bit-exact.
ESTIMATE_ARCHETYPE = "Estimate"
ESTIMATE_F64 = "xyz_f64"
#: The log-likelihood components of each particle, on ``<root>world/particles/<joint>`` (and
#: on each view's 2D particles): one float32 component per name (``colour``, ``C1/colour``,
#: ``lookahead``, ...), column ``<entity>:LogLikelihood:<name>``.
COMPONENTS_ARCHETYPE = "LogLikelihood"
#: Property fields that are lists even with one element (the others are stored as
#: one-element lists by ``rr.AnyValues`` and read back as scalars).
LIST_FIELDS = frozenset(
    {
        "joints",
        "image_size",
        "hs_bins",
        "view_names",
        "view_videos",
        "view_video_paths",
        "view_sha256",
        "view_background_sha256",
        "view_image_sizes",
        "views_chosen",
    }
)

#: The property describing the clip and how it was loaded. Its fields:
#:
#: - ``video``, ``sidecar`` (file names), ``video_path``, ``sidecar_path`` (as given, or the
#:   names with ``--redact``), ``video_sha256``, ``sidecar_sha256``: the first view's video
#:   and the sidecar (a HumanEva-I trial read in place: its ``.c3d``);
#: - ``schema``: ``jcmm-clip/1``, ``jcmm-clip/2`` or ``humaneva-i`` (read in place);
#: - ``view_names``, ``view_videos``, ``view_video_paths``, ``view_sha256``: every view, in
#:   the clip's order (one list entry per view, one-view clips included);
#: - ``view_background_sha256``: each view's background file's digest (``""`` for a view
#:   without one; absent in recordings made before backgrounds were digested);
#: - ``view_image_sizes``: each view's camera image size, ``"WxH"`` (absent in recordings
#:   made before 2026-12-24);
#: - what chose the views and frames: ``views_chosen`` (``--views``, absent without it),
#:   ``keep_first_frames``, ``camera_cal``/``camera_cal_sha256`` (``--camera``),
#:   ``joint_map``/``joint_map_sha256`` (``--joint-map``), each absent when not given;
#: - ``frame_count``, ``fps``, ``joints``, ``image_size``.
CLIP_PROPERTY = "clip"
#: ``schema`` of a HumanEva-I trial read in place (the others are the sidecar's schema).
HUMANEVA_SCHEMA = "humaneva-i"


class RecordingReadError(JcmmError):
    """The recording cannot be read (one line naming the path and why)."""


def tracker_property(root: str) -> str:
    """The property holding the tracker configuration of ``root`` (``""``, ``jcmm``, ...)."""
    return f"tracker_{root}" if root else "tracker"


def applied_property(root: str) -> str:
    """The property holding what the configuration of ``root`` became for the clip
    (``TrackerConfig.changes_for_clip``: a moving root tracked), when it changed anything."""
    return f"applied_{root}" if root else "applied"


def result_property(root: str) -> str:
    """The property holding the run's frames and metrics of ``root`` (written at the end)."""
    return f"result_{root}" if root else "result"


def estimate_column(root: str) -> str:
    """The column of the lossless estimate of ``root``."""
    prefix = f"/{root}/" if root else "/"
    return f"{prefix}world/estimate:{ESTIMATE_ARCHETYPE}:{ESTIMATE_F64}"


def _unwrap(key: str, value: Any) -> Any:
    if isinstance(value, list) and key not in LIST_FIELDS and len(value) == 1:
        return value[0]
    return value


@dataclass(frozen=True)
class RecordedView:
    """One view of the recorded clip: its name, video (file name and path) and digest, and
    its background file's digest (``""``: none)."""

    name: str
    video: str
    video_path: str
    sha256: str
    background_sha256: str = ""
    #: ``"WxH"``, the view's camera image size (``""``: not recorded).
    image_size: str = ""


@dataclass
class RecordedRun:
    """One tracker's run in a recording (the only one, or a ``--compare`` root)."""

    root: str
    #: The tracker configuration as stored (``TrackerConfig.as_dict()`` field by field).
    tracker: dict[str, Any]
    #: ``first_frame``, ``last_frame``, ``frames``, ``interrupted``, ``metrics`` (per joint,
    #: ``JointMetrics.as_dict()``), ``ms_tracking``, ``ms_total``; None for a recording made
    #: before the property existed, or a run that ended before its summary was written.
    result: dict[str, Any] | None
    #: The frames that have an estimate, in order.
    frames: list[int]
    #: Whether the estimates are stored losslessly (float64), i.e. a replay can be checked.
    lossless: bool
    #: The fields the clip changed (``TrackerConfig.changes_for_clip``, with ``reason``):
    #: empty when it changed none, or for a recording made before the property existed.
    applied: dict[str, Any] = field(default_factory=dict)

    @property
    def label(self) -> str:
        return f"{self.root}/" if self.root else "(the run)"


@dataclass
class RecordedFile:
    """A recording opened for reading: its properties and runs; series read on demand."""

    path: Path
    size: int
    application_id: str
    recording_id: str
    #: property name -> field -> value (lists of one element unwrapped).
    properties: dict[str, dict[str, Any]]
    entities: list[str]
    runs: list[RecordedRun] = field(default_factory=list)
    _lazy: Any = None
    _store: Any = None

    # -- properties ------------------------------------------------------------------------
    def prop(self, name: str) -> dict[str, Any] | None:
        return self.properties.get(name)

    @property
    def name(self) -> str | None:
        return (self.prop("RecordingInfo") or {}).get("name")

    @property
    def start_time_ns(self) -> int | None:
        return (self.prop("RecordingInfo") or {}).get("start_time")

    @property
    def clip(self) -> dict[str, Any]:
        """The ``clip`` property (empty when not recorded)."""
        return self.prop(CLIP_PROPERTY) or {}

    @property
    def views(self) -> list[RecordedView]:
        """Every view of the recorded clip, in order. A recording made before the views were
        stored gives its one video as one view named ``camera``."""
        clip = self.clip
        names = clip.get("view_names")
        if names is None:
            if "video" not in clip:
                return []
            return [
                RecordedView(
                    "camera",
                    clip["video"],
                    clip.get("video_path", clip["video"]),
                    clip.get("video_sha256", ""),
                )
            ]
        videos = clip.get("view_videos") or []
        paths = clip.get("view_video_paths") or videos
        digests = clip.get("view_sha256") or []
        backgrounds = clip.get("view_background_sha256") or [""] * len(names)
        sizes = clip.get("view_image_sizes") or [""] * len(names)
        return [
            RecordedView(*fields)
            for fields in zip(names, videos, paths, digests, backgrounds, sizes, strict=False)
        ]

    @property
    def synth(self) -> dict[str, Any] | None:
        """The clip's ``synth`` provenance block, as the sidecar had it (None: not rendered,
        or recorded before the property existed)."""
        stored = self.prop("synth")
        if not stored or "json" not in stored:
            return None
        return json.loads(stored["json"])

    # -- series ------------------------------------------------------------------------------
    def _table(self, entity: str, index: str | None = "frame"):
        """The arrow table of ``entity`` (its own columns only)."""
        store = self._read([entity])
        try:
            return store.reader(index=index, contents=entity).to_arrow_table()
        except Exception as exc:  # an entity without rows on this index
            raise RecordingReadError(
                f"{self.path}: cannot read {entity}: {_one_line(exc)}"
            ) from None

    def _read(self, contents: list[str]):
        if self._store is not None:
            return self._store
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                return self._lazy.stream().filter(content=contents).collect()
            except Exception as exc:
                raise RecordingReadError(f"{self.path}: {_one_line(exc)}") from None

    def estimates(self, root: str) -> tuple[np.ndarray, np.ndarray | None]:
        """``(frames, estimates)``: the frames with an estimate and the lossless ``(F, K, 3)``
        float64 estimates (None when the recording has no lossless column)."""
        entity = f"/{root}/world/estimate" if root else "/world/estimate"
        table = self._table(entity)
        frames = np.asarray(table.column("frame").to_pylist(), dtype=np.int64)
        name = estimate_column(root)
        if name not in table.column_names:
            return frames, None
        column = table.column(name).combine_chunks()
        values = column.flatten().to_numpy(zero_copy_only=False).astype(np.float64, copy=False)
        lengths = np.asarray(column.value_lengths().to_numpy(zero_copy_only=False))
        if len(set(lengths.tolist())) > 1 or (len(lengths) and lengths[0] % 3):
            raise RecordingReadError(f"{self.path}: {name} has rows of different lengths")
        k = int(lengths[0]) // 3 if len(lengths) else 0
        order = np.argsort(frames, kind="stable")
        return frames[order], values.reshape(len(frames), k, 3)[order]

    def components(self, root: str, joint: str, frame: int) -> dict[str, np.ndarray]:
        """The log-likelihood components of ``joint``'s particles at ``frame``: name ->
        ``(N,)`` float32, in particle order (empty when none were recorded: an SPF run, a
        recording made before they were, a frame or joint without particles)."""
        prefix = f"/{root}/" if root else "/"
        entity = f"{prefix}world/particles/{path_part(joint)}"
        if entity not in self.entities:
            return {}
        table = self._table(entity)
        head = f"{entity}:{COMPONENTS_ARCHETYPE}:"
        names = [c for c in table.column_names if c.startswith(head)]
        if not names:
            return {}
        rows = [i for i, f in enumerate(table.column("frame").to_pylist()) if f == frame]
        out: dict[str, np.ndarray] = {}
        for column in names:
            values = [table.column(column)[i].as_py() for i in rows]
            values = [v for v in values if v is not None]
            if values:
                out[column[len(head) :]] = np.asarray(values[-1], dtype=np.float32)
        return out

    def best_components(self, root: str, joint: str) -> dict[str, tuple[list[int], list[float]]]:
        """The per-frame series of the best particle's log-likelihood (``total``) and its
        components of ``joint`` (``metrics/likelihood/<joint>/...``): name -> (frames,
        values), NaN where no particle scored; empty when not recorded."""
        prefix = f"/{root}/" if root else "/"
        base = f"{prefix}metrics/likelihood/{path_part(joint)}/"
        out: dict[str, tuple[list[int], list[float]]] = {}
        for entity in self.entities:
            if not entity.startswith(base):
                continue
            table = self._table(entity)
            column = f"{entity}:Scalars:scalars"
            if column not in table.column_names:
                continue
            frames = table.column("frame").to_pylist()
            values = table.column(column).to_pylist()
            pairs = sorted(
                (f, v[0] if v else math.nan) for f, v in zip(frames, values, strict=True)
            )
            out[entity[len(base) :]] = ([f for f, _ in pairs], [v for _, v in pairs])
        return out

    def summary_text(self, root: str) -> str | None:
        entity = f"/{root}/summary" if root else "/summary"
        if entity not in self.entities:
            return None
        rows = self._table(entity, index=None).to_pylist()
        texts = rows[0].get(f"{entity}:TextDocument:text") if rows else None
        return texts[0] if texts else None

    def errors_3d(self, root: str, joint: str) -> tuple[list[int], list[float]]:
        """The recorded 3D error series of ``joint`` (frames, mm): empty when absent."""
        prefix = f"/{root}/" if root else "/"
        entity = f"{prefix}metrics/error/{path_part(joint)}"
        if entity not in self.entities:
            return [], []
        table = self._table(entity)
        column = f"{entity}:Scalars:scalars"
        if column not in table.column_names:
            return [], []
        frames = table.column("frame").to_pylist()
        values = [
            row[3] if row and len(row) > 3 else math.nan for row in table.column(column).to_pylist()
        ]
        pairs = sorted(zip(frames, values, strict=True))
        return [f for f, _ in pairs], [v for _, v in pairs]

    def lost(self, root: str) -> dict[str, list[int]] | None:
        """What a lost-frame detector recorded for ``root``: series name -> lost frames.

        Any entity of the run whose path has a ``lost`` part (``lost``, ``metrics/lost``,
        ``metrics/lost/<joint>``, ...) is read: a Scalars series counts a frame as lost where
        its value is non-zero (one entry per series, named by its SeriesPoints/SeriesLines
        names when logged), any other entity where it has a row. None: nothing recorded.
        """
        prefix = f"/{root}/" if root else "/"
        others = [f"/{r.root}/" for r in self.runs if r.root and r.root != root]
        found = [
            e
            for e in self.entities
            if e.startswith(prefix)
            and not any(e.startswith(o) for o in others)
            and "lost" in e[len(prefix) :].split("/")
        ]
        if not found:
            return None
        out: dict[str, list[int]] = {}
        for entity in found:
            try:
                table = self._table(entity)
            except RecordingReadError:
                continue
            if "frame" not in table.column_names:
                continue
            frames = table.column("frame").to_pylist()
            scalars = f"{entity}:Scalars:scalars"
            if scalars in table.column_names:
                names = self._series_names(entity)
                per_series: dict[int, list[int]] = {}
                for frame, values in zip(frames, table.column(scalars).to_pylist(), strict=True):
                    for i, v in enumerate(values or []):
                        per_series.setdefault(i, [])
                        if v is not None and math.isfinite(v) and v != 0:
                            per_series[i].append(frame)
                for i, lost in sorted(per_series.items()):
                    label = names[i] if i < len(names) else f"{entity}[{i}]"
                    out[label] = sorted(set(lost))
            else:
                data = [c for c in table.column_names if c.startswith(f"{entity}:")]
                rows = table.select(data).to_pylist() if data else []
                lost = [
                    f
                    for f, r in zip(frames, rows, strict=True)
                    if any(v is not None for v in r.values())
                ]
                out[entity] = sorted(set(lost))
        return out

    def _series_names(self, entity: str) -> list[str]:
        try:
            rows = self._table(entity, index=None).to_pylist()
        except RecordingReadError:
            return []
        for row in rows:
            for kind in ("SeriesPoints", "SeriesLines"):
                names = row.get(f"{entity}:{kind}:names")
                if names:
                    return list(names)
        return []


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def path_part(name: str) -> str:
    """A name (a joint's, a view's, a component's part) as one entity path part, escaped:
    ``right_elbow`` stays itself, and a sidecar's ``a\\b`` or ``right elbow`` must not merge
    with another joint's entity."""
    import rerun as rr  # here: `jcmm-viz --help` need not load Rerun

    return rr.escape_entity_path_part(name)


def _read_properties(store) -> dict[str, dict[str, Any]]:
    table = store.reader(index=None, contents="/__properties/**").to_arrow_table()
    rows = table.to_pylist()
    out: dict[str, dict[str, Any]] = {}
    for key, value in (rows[0] if rows else {}).items():
        if not key.startswith("property:") or value is None:
            continue
        _, group, name = key.split(":", 2)
        name = name.rsplit(":", 1)[-1]  # without an archetype (the synth block has one)
        out.setdefault(group, {})[name] = _unwrap(name, value)
    return out


def open_recording(path: str | os.PathLike) -> RecordedFile:
    """Open ``path`` and read its properties and runs (:class:`RecordingReadError` in one
    line for a missing, unreadable or foreign file)."""
    import rerun as rr  # here: `jcmm-viz --help` need not load Rerun

    path = Path(os.fspath(path))
    if not path.exists():
        raise RecordingReadError(f"{path}: no such recording")
    if path.is_dir():
        raise RecordingReadError(f"{path}: is a directory, not a recording")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no footer" is handled below
        try:
            reader = rr.chunk.RrdReader(str(path))
            recordings = reader.recordings()
        except Exception as exc:
            raise RecordingReadError(
                f"{path}: not a readable Rerun recording ({_one_line(exc)})"
            ) from None
        if not recordings:
            raise RecordingReadError(f"{path}: holds no recording (only a blueprint?)")
        entry = recordings[0]
        if entry.application_id != APPLICATION_ID:
            raise RecordingReadError(
                f"{path}: not a jcmm-viz recording (application {entry.application_id!r})"
            )
        lazy = store = None
        try:
            lazy = reader.store(store=entry)
            schema = lazy.schema()
            props = lazy.stream().filter(content=["/__properties/**"]).collect()
        except Exception:  # no footer: read it whole
            try:
                store = props = reader.stream(store=entry).collect()
                schema = store.schema()
            except Exception as exc:
                raise RecordingReadError(
                    f"{path}: not a readable Rerun recording ({_one_line(exc)})"
                ) from None
        try:
            properties = _read_properties(props)
        except Exception as exc:
            raise RecordingReadError(
                f"{path}: cannot read its properties ({_one_line(exc)})"
            ) from None
    entities = sorted(str(e) for e in schema.entity_paths())
    recorded = RecordedFile(
        path=path,
        size=path.stat().st_size,
        application_id=entry.application_id,
        recording_id=entry.recording_id,
        properties=properties,
        entities=entities,
        _lazy=lazy,
        _store=store,
    )
    columns = set(schema.column_names())
    for name in sorted(properties):
        if name != "tracker" and not name.startswith("tracker_"):
            continue
        root = "" if name == "tracker" else name[len("tracker_") :]
        estimate = f"/{root}/world/estimate" if root else "/world/estimate"
        frames: list[int] = []
        if estimate in entities:
            frames = sorted(recorded._table(estimate).column("frame").to_pylist())
        recorded.runs.append(
            RecordedRun(
                root=root,
                tracker=dict(properties[name]),
                result=_result(properties.get(result_property(root))),
                frames=frames,
                lossless=estimate_column(root) in columns,
                applied=dict(properties.get(applied_property(root)) or {}),
            )
        )
    if not recorded.runs:
        raise RecordingReadError(f"{path}: has no tracker configuration (not a tracking run?)")
    return recorded


def _result(stored: dict[str, Any] | None) -> dict[str, Any] | None:
    if not stored:
        return None
    out = dict(stored)
    if isinstance(out.get("metrics"), str):
        out["metrics"] = json.loads(out["metrics"])
    if out.get("interrupted") == "":
        out["interrupted"] = None
    return out


def frame_ranges(frames: Iterable[int]) -> str:
    """``[0, 1, 2, 5, 7, 8]`` -> ``"0-2, 5, 7-8"``."""
    frames = sorted(set(frames))
    parts: list[str] = []
    i = 0
    while i < len(frames):
        j = i
        while j + 1 < len(frames) and frames[j + 1] == frames[j] + 1:
            j += 1
        parts.append(str(frames[i]) if i == j else f"{frames[i]}-{frames[j]}")
        i = j + 1
    return ", ".join(parts)
