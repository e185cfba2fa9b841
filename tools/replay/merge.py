"""Several recorders' files as one recording: the fleet's and each truck's black box, merged by message identity.

A site records twice: the fleet server records everything it hears, and each truck records its own topics on
board, so nothing is lost while the truck's Wi-Fi is down. Given files of several recorders, every message is
kept once. A message's identity is its topic and its payload bytes, which carry the publisher's stamp and
values; a payload recorded n times by one recorder and m times by another is kept max(n, m) times (a status
repeated on purpose stays repeated). Receive times are on each recorder's clock: a black box's times are mapped
onto the reference recording's by the median difference over the messages both recorded. The reference is the
recorder that heard the most topics (the fleet's, when it is given).

The files of one recorder are the parts in one folder with one name prefix (``<prefix>-<UTC time>.mcap``).
"""

from __future__ import annotations

import re
import statistics
from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from tools.replay.fast import Groups, TopicGroup, read_grouped
from tools.replay.read import ReadReport, Record, read_files

PART_NAME = re.compile(r"^(?P<prefix>.*)-\d{8}T\d{6}(\.\d+)?Z$")
GAP_JOIN = 1.0
"""s: messages a recording lacked closer than this together are reported as one gap."""


def recorder_of(path: Path) -> str:
    """Which recorder wrote ``path``: its folder and the name before the part's start time."""
    match = PART_NAME.match(path.stem)
    return str(path.parent / (match["prefix"] if match else path.stem))


def by_recorder(paths: Iterable[Path]) -> dict[str, list[Path]]:
    """The paths grouped by recorder, each group in name (start-time) order."""
    groups: dict[str, list[Path]] = defaultdict(list)
    for path in paths:
        groups[recorder_of(path)].append(path)
    return {name: sorted(parts) for name, parts in sorted(groups.items())}


@dataclass
class Gap:
    start_ns: int
    end_ns: int
    messages: int


@dataclass
class SourceMerge:
    """What one recorder added to the reference."""

    recorder: str
    messages: int
    shared: int
    added: int
    offset_ns: int
    """Reference time minus this recorder's time, median over the shared messages (0 when none)."""
    gaps: list[Gap] = field(default_factory=list)
    """Where the reference lacked this recorder's messages, on the reference clock."""


@dataclass
class MergeReport:
    reference: str
    reference_messages: int
    sources: list[SourceMerge] = field(default_factory=list)

    def lines(self, origin_ns: int) -> list[str]:
        """One line per merged recorder; gap times in s from ``origin_ns``."""
        out = []
        for source in self.sources:
            gaps = ", ".join(
                f"{(g.start_ns - origin_ns) / 1e9:.1f}–{(g.end_ns - origin_ns) / 1e9:.1f} s ({g.messages})"
                for g in source.gaps[:10]
            )
            if len(source.gaps) > 10:
                gaps += f", … {len(source.gaps) - 10} more"
            clock = (
                f"its clock {source.offset_ns / 1e6:+.1f} ms from {source.shared} shared messages"
                if source.shared
                else "no message in common: its clock taken as the reference's"
            )
            lacked = f"{source.added} the reference lacked"
            if gaps:
                lacked += f", in {len(source.gaps)} gap(s): {gaps}"
            out.append(f"merged {source.recorder} into {self.reference}: {source.messages} messages, {lacked}; {clock}")
        return out


def _gaps(times: list[int]) -> list[Gap]:
    gaps: list[Gap] = []
    for t in sorted(times):
        if gaps and t - gaps[-1].end_ns <= GAP_JOIN * 1e9:
            gaps[-1].end_ns = t
            gaps[-1].messages += 1
        else:
            gaps.append(Gap(t, t, 1))
    return gaps


def _pair(reference: list[int], other: list[int], offset: int) -> list[int]:
    """The indices of ``other``'s copies of one payload that the reference lacks: each reference copy takes the
    nearest of ``other``'s (on the reference clock), the copies left over are the extras."""
    if len(other) <= len(reference):
        return []
    free = list(range(len(other)))
    for t in reference:
        nearest = min(free, key=lambda i: abs(other[i] + offset - t))
        free.remove(nearest)
    return free


def _merge_one(merged: Groups, name: str, other: Groups) -> SourceMerge:
    """Add ``other``'s messages the merged recording lacks, its times mapped onto the merged clock.

    The clock offset is the median over payloads both have exactly once; a payload either has several times
    (a status repeated on purpose) is paired copy by copy, nearest in time."""
    by_payload: dict[str, tuple[dict[bytes, list[int]], dict[bytes, list[int]]]] = {}
    unique_offsets: list[int] = []
    count = shared = 0
    for topic, group in other.items():
        count += len(group.data)
        theirs: dict[bytes, list[int]] = defaultdict(list)
        for t, data in zip(group.log_time, group.data, strict=True):
            theirs[data].append(t)
        ours: dict[bytes, list[int]] = defaultdict(list)
        base = merged.get(topic)
        if base is not None:
            for t, data in zip(base.log_time, base.data, strict=True):
                if data in theirs:
                    ours[data].append(t)
        for data, times in theirs.items():
            known = ours.get(data, [])
            shared += min(len(known), len(times))
            if len(known) == 1 and len(times) == 1:
                unique_offsets.append(known[0] - times[0])
        by_payload[topic] = (ours, theirs)
    offset = int(statistics.median(unique_offsets)) if unique_offsets else 0
    added: list[int] = []
    for topic, (ours, theirs) in by_payload.items():
        extra = [
            (times[i] + offset, data)
            for data, times in theirs.items()
            for i in _pair(ours.get(data, []), times, offset)
        ]
        if not extra:
            continue
        group = merged.setdefault(topic, TopicGroup())
        rows = sorted([*zip(group.log_time, group.data, strict=True), *extra], key=lambda row: row[0])
        group.log_time[:] = [t for t, _ in rows]
        group.data[:] = [data for _, data in rows]
        added.extend(t for t, _ in extra)
    return SourceMerge(name, count, shared, len(added), offset, _gaps(added))


def merge(recordings: dict[str, Groups]) -> tuple[Groups, MergeReport | None]:
    """One recording from several recorders' (``None`` for the report when there is only one)."""
    if len(recordings) == 1:
        return next(iter(recordings.values())), None

    def size(name: str) -> tuple[int, int]:
        return len(recordings[name]), sum(len(g.data) for g in recordings[name].values())

    reference = max(recordings, key=size)
    merged = recordings[reference]
    report = MergeReport(reference, size(reference)[1])
    for name, groups in recordings.items():
        if name != reference:
            report.sources.append(_merge_one(merged, name, groups))
    return merged, report


def read_merged(paths: Iterable[Path], report: ReadReport, vehicle: str | None = None, root: str = "fleet") -> Groups:
    """Every recorder's parts read in order, then merged (what was merged goes into ``report.merge_lines``)."""
    recordings = {name: read_grouped(parts, report, vehicle, root) for name, parts in by_recorder(paths).items()}
    if not recordings:
        return {}
    merged, merge_report = merge(recordings)
    if merge_report is not None:
        report.duplicates = sum(s.shared for s in merge_report.sources)
        report.messages -= report.duplicates
        origin = min((g.log_time[0] for g in merged.values() if g.log_time), default=0)
        report.merge_lines = merge_report.lines(origin)
    return merged


def merged_records(paths: list[Path], report: ReadReport, root: str = "fleet") -> Iterable[Record]:
    """The messages of ``paths`` as records: straight from the files for one recorder, merged for several (the
    merged records' publish time is their receive time on the reference clock)."""
    if len(by_recorder(paths)) == 1:
        return read_files(paths, report)
    groups = read_merged(paths, report, root=root)
    return (
        Record(topic, t, t, data)
        for topic, group in groups.items()
        for t, data in zip(group.log_time, group.data, strict=True)
    )
