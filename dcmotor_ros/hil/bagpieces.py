# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
A rosbag2 directory read one piece (storage file) at a time, a damaged piece skipped.

``metadata.yaml`` lists the pieces; each is opened on its own with rosbags' reader of a single
``.mcap`` or ``.db3`` file.  The first time a piece is read in full its messages are counted
against its own index: a piece that cannot be opened, read to its end or holds fewer messages
than its index says is skipped, with one warning naming the file and the reason, and the other
pieces are read.  When no piece is left, or ``metadata.yaml`` cannot be read, :class:`BagError`
names the bag and every file's reason.  Messages: (topic, type, stamp in ns, CDR bytes).
"""

from __future__ import annotations

import os
import warnings
from collections import Counter
from pathlib import PurePath
from typing import Callable, Collection

import yaml
from rosbags.rosbag2 import Reader, ReaderError

from .errors import BagError, BagWarning

__all__ = ['BagPieces', 'Message']

#: One message of a bag: topic, message type, stamp (ns), serialized (CDR) bytes.
Message = tuple[str, str, int, bytes]


class _Damaged(Exception):
    """A piece that opened but does not read back as its index says."""


def _reason(exc: BaseException, file: str) -> str:
    """Say in a few words why ``file`` cannot be read (without repeating its path)."""
    if isinstance(exc, FileNotFoundError):
        return 'missing'
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror
    text = str(exc).replace(f' {file!r}', '').replace(f' {file}', '').rstrip('.')
    if isinstance(exc, (ReaderError, _Damaged)) and text:
        return text
    return f'{type(exc).__name__}: {text}' if text else type(exc).__name__


def _warn(text: str) -> None:
    warnings.warn(text, BagWarning, stacklevel=2)


class BagPieces:
    """
    The pieces of one bag, read one by one; those that cannot be read are skipped.

    Parameters
    ----------
    path : path-like
        The bag directory (holding ``metadata.yaml``).
    warn : callable, optional
        Called with one line per skipped piece (naming the file and the reason); default
        :func:`warnings.warn` with :class:`~dcmotor_ros.hil.errors.BagWarning`.

    Raises
    ------
    BagError
        When ``metadata.yaml`` is missing or cannot be read, or the bag is compressed.

    """

    def __init__(self, path: str | os.PathLike,
                 warn: Callable[[str], None] | None = None) -> None:
        self.path = os.fspath(path)
        self._warn = warn or _warn
        meta = os.path.join(self.path, 'metadata.yaml')
        try:
            with open(meta, encoding='utf-8') as fh:
                doc = yaml.safe_load(fh)
        except OSError as exc:
            raise BagError(f'{self.path}: not a rosbag2 directory ({meta}: {exc.strerror})'
                           ) from None
        except (yaml.YAMLError, UnicodeDecodeError) as exc:
            mark = getattr(exc, 'problem_mark', None)
            where = f', line {mark.line + 1} column {mark.column + 1}' if mark else ''
            what = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
            raise BagError(f'{meta}: cannot be read as YAML ({what}{where})') from None
        info = doc.get('rosbag2_bagfile_information') if isinstance(doc, dict) else None
        names = info.get('relative_file_paths') if isinstance(info, dict) else None
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise BagError(f'{meta}: not a rosbag2 metadata file (no '
                           'rosbag2_bagfile_information with relative_file_paths)')
        mode = str(info.get('compression_mode') or '').lower()
        if mode not in ('', 'none'):
            raise BagError(f'{meta}: compression_mode {mode!r}: compressed bags are not read')
        self.info: dict = info
        #: The pieces metadata.yaml lists, in order (paths).
        self.files = [os.path.join(self.path, PurePath(n).name) for n in names]
        #: Pieces skipped so far: path -> why it cannot be read.
        self.skipped: dict[str, str] = {}
        self._checked: set[str] = set()

    def custom_data(self) -> dict[str, str]:
        """Return the custom data pairs of ``metadata.yaml`` (empty when it has none)."""
        data = self.info.get('custom_data') or {}
        return {str(k): str(v) for k, v in data.items()} if isinstance(data, dict) else {}

    def _piece(self, file: str, topics: Collection[str] | None, start: int | None,
               stop: int | None, check: bool) -> tuple[list, list[Message]]:
        """Return the connections and the wanted messages of one piece; raise if damaged."""
        if not os.path.isfile(file):
            raise FileNotFoundError(file)
        with Reader(file) as reader:  # one storage file, by its suffix
            conns = list(reader.connections)
            keep = {c.id for c in conns if topics is None or c.topic in topics}
            if file in self._checked or not check:
                sel = [c for c in conns if c.id in keep]
                got = list(reader.messages(sel, start, stop)) if sel else []
            else:
                seen: Counter = Counter()
                got = []
                for conn, stamp, data in reader.messages():
                    seen[conn.id] += 1
                    if conn.id in keep and (start is None or stamp >= start) and (
                            stop is None or stamp < stop):
                        got.append((conn, stamp, data))
                if any(seen[c.id] != c.msgcount for c in conns):
                    raise _Damaged(f'{sum(seen.values())} of the '
                                   f'{sum(c.msgcount for c in conns)} messages its index counts '
                                   'could be read')
                self._checked.add(file)
        return conns, [(c.topic, c.msgtype, int(s), bytes(d)) for c, s, d in got]

    def _each(self, op: Callable[[str], object]) -> list:
        """Return ``op(file)`` of every readable piece; skip (and say) those that raise."""
        out, failed = [], {}
        for file in self.files:
            if file in self.skipped:
                continue
            try:
                out.append(op(file))
            except Exception as exc:  # noqa: BLE001 - a damaged file makes rosbags raise anything
                failed[file] = _reason(exc, file)
        self.skipped.update(failed)
        if self.files and len(self.skipped) == len(self.files):
            raise BagError(f'{self.path}: no piece of the bag can be read: ' + '; '.join(
                f'{f}: {why}' for f, why in self.skipped.items()))
        for file, why in failed.items():
            self._warn(f'{file}: cannot be read ({why}); skipped, the other pieces of '
                       f'{self.path} are read')
        return out

    def read(self, topics: Collection[str] | None = None, start: int | None = None,
             stop: int | None = None, parse: Callable[[list[Message]], list] | None = None,
             check: bool = True) -> list:
        """
        Return the messages of ``topics`` stamped in [start, stop) of every readable piece.

        Pieces in the order listed, each piece's messages in time order.  ``parse`` turns one
        piece's messages into what is returned for it, inside the piece's guard: a piece whose
        messages it cannot parse is skipped too.  ``check=False`` reads only the messages asked
        for, without counting the piece's others (for a window of a piece not read in full).
        """
        def op(file: str) -> list:
            _, msgs = self._piece(file, topics, start, stop, check)
            return parse(msgs) if parse is not None else msgs

        return [item for part in self._each(op) for item in part]

    def counts(self) -> dict[str, tuple[str, int]]:
        """Return ``topic -> (message type, message count)`` over the readable pieces."""
        out: dict[str, tuple[str, int]] = {}
        for conns in self._each(lambda f: self._piece(f, (), None, None, True)[0]):
            for c in conns:
                n = out.get(c.topic, (c.msgtype, 0))[1]
                out[c.topic] = (c.msgtype, n + c.msgcount)
        return out

    def skipped_in(self, start: int, end: int) -> dict[str, str]:
        """
        Return the skipped pieces whose messages may lie in [start, end] (ns): path -> why.

        From the spans ``metadata.yaml`` records per file; a skipped piece without one may.
        """
        spans = {}
        for f in self.info.get('files') or []:
            try:
                t0 = int(f['starting_time']['nanoseconds_since_epoch'])
                spans[os.path.join(self.path, PurePath(f['path']).name)] = (
                    t0, t0 + int(f['duration']['nanoseconds']))
            except (KeyError, TypeError, ValueError):
                continue
        return {file: why for file, why in self.skipped.items()
                if file not in spans or (spans[file][0] <= end and start <= spans[file][1])}
