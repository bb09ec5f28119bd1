"""The master's recorder: the chosen variables sampled into a NumPy table
that grows in chunks (:class:`Recorder`)."""

from __future__ import annotations

from typing import Mapping, Optional, Sequence

import numpy as np

from cosim.fast_path import FastPath
from cosim.instance import READ_GETTERS, FmuInstance


class Recorder:
    """Samples chosen variables into a NumPy table, growing in chunks (as FMPy's ``Recorder``).

    Nothing is allocated for the whole run up front: a run of 10^6 s at a
    0.05 s interval would need 2*10^7 rows; the table grows by
    ``chunk_rows`` rows at a time and only what was sampled is kept.

    Values the master already holds are taken, not read again:
    a column that is a connected output of its FMU is copied from that FMU's
    :class:`cosim.fast_path.FastPath` output buffer, filled by the
    ``fmi2GetReal`` after its last step; only the other columns cost FMI
    calls (one per FMU and type).  The copy is the value a fresh read would
    return, because between an FMU's output read and a sample the master
    makes no call on that FMU (a step is set inputs, doStep, get outputs),
    with two exceptions, both read through FMI instead: the first row
    (after initialization the master sets every FMU's inputs after reading
    its outputs; :meth:`sample` with ``through_fmi``) and, for the rest of
    the run, an FMU whose parameters an event set between steps
    (:meth:`read_through_fmi`).

    Parameters
    ----------
    instances : mapping of component name to FmuInstance
    columns : sequence of str
        ``component.variable`` names; the result adds a ``time`` column first.
    chunk_rows : int
    held : mapping of component name to FastPath, optional
        The buffers of the outputs the master reads at each step.
    """

    def __init__(self, instances: Mapping[str, FmuInstance], columns: Sequence[str],
                 chunk_rows: int = 4096, held: Optional[Mapping[str, FastPath]] = None):
        self.columns = list(columns)
        self.chunk_rows = int(chunk_rows)
        self._chunks: list[np.ndarray] = []
        self._chunk = np.empty((0, len(self.columns) + 1))
        self._row = 0
        self._held = dict(held or {})
        self._instances = dict(instances)
        self._through_fmi: set[str] = set()
        # every column through FMI: (read, row indices) per instance
        self._readers = [self._reader(name, self._names(name)) for name in instances
                         if self._names(name)]
        self._build()

    def _names(self, name: str) -> list[str]:
        return [c.partition(".")[2] for c in self.columns if c.partition(".")[0] == name]

    def _reader(self, name: str, names: Sequence[str]):
        positions = [self.columns.index(f"{name}.{n}") + 1 for n in names]
        return self._instances[name].row_reader(names, positions)

    def _build(self) -> None:
        """The per-row work: copies from the held buffers, FMI reads for the rest."""
        self._copies = []           # (row indices, buffer view, indices in the buffer)
        self._held_readers = []
        self._held_copies = []      # (column, component, index in its outputs), for the C loop
        for name in self._instances:
            names = self._names(name)
            fast = self._held.get(name) if name not in self._through_fmi else None
            held = [n for n in names if fast is not None and n in fast.output_names]
            self._held_copies += [(self.columns.index(f"{name}.{n}") + 1, name,
                                   fast.output_names.index(n)) for n in held]
            if held:
                # one NumPy assignment per FMU: row[rows] = outputs[indices]
                self._copies.append((
                    np.array([self.columns.index(f"{name}.{n}") + 1 for n in held], dtype=np.intp),
                    np.ctypeslib.as_array(fast.outputs),
                    np.array([fast.output_names.index(n) for n in held], dtype=np.intp)))
            rest = [n for n in names if n not in held]
            if rest:
                self._held_readers.append(self._reader(name, rest))
                self._held_readers[-1].component = name
        self._copies = tuple(self._copies)
        self._held_readers = tuple(self._held_readers)

    def native(self) -> Optional[tuple]:
        """What :meth:`sample` does (without ``through_fmi``) for the C loop:
        ``(copies, reads, origins)`` with ``copies`` as ``(column, component,
        output index)``, ``reads`` as ``cosim/native/ticks.c`` takes them and
        ``origins`` ``(component, getter)`` per read (FMI 2.0 and 3.0 getters);
        None when a reader has no C form (no ``native``).  Valid until
        :meth:`read_through_fmi`."""
        reads, origins = [], []
        for reader in self._held_readers:
            if getattr(reader, "native", None) is None:      # a reader without a C form
                return None
            reads += reader.native
            origins += [(reader.component, READ_GETTERS[r[0]]) for r in reader.native]
        return tuple(self._held_copies), tuple(reads), tuple(origins)

    def instance(self, name: str) -> FmuInstance:
        return self._instances[name]

    def buffer(self) -> tuple[np.ndarray, int]:
        """``(chunk, row)``: the chunk :meth:`sample` fills and its next row
        (a full or empty chunk when :meth:`sample` would start a new one)."""
        return self._chunk, self._row

    def filled(self, row: int) -> None:
        """Rows of the current chunk up to ``row`` were written (by the C loop)."""
        self._row = row

    def read_through_fmi(self, name: str) -> None:
        """From now on read ``name``'s columns through FMI (its held outputs may be stale)."""
        if name in self._held and name not in self._through_fmi:
            self._through_fmi.add(name)
            self._build()

    def sample(self, t: float, through_fmi: bool = False) -> None:
        """Store the row at time ``t`` [s]: held values and the other columns read now
        (``through_fmi``: every column read now)."""
        if self._row == len(self._chunk):
            self._chunk = np.full((self.chunk_rows, len(self.columns) + 1), np.nan)
            self._chunks.append(self._chunk)
            self._row = 0
        row = self._chunk[self._row]
        row[0] = t
        if through_fmi:
            readers = self._readers
        else:
            readers = self._held_readers
            for where, buffer, index in self._copies:
                row[where] = buffer[index]
        for read_into in readers:
            read_into(row)
        self._row += 1

    @property
    def rows(self) -> int:
        return (len(self._chunks) - 1) * self.chunk_rows + self._row if self._chunks else 0

    def result(self, release: bool = False) -> np.ndarray:
        """The rows sampled so far as a structured array (``time`` then the columns).

        ``release``: free each chunk as soon as it is copied, and leave the
        recorder empty (the master, once at the end of a run): the table is
        then held about once at the moment of the copy, not twice.
        """
        dtype = np.dtype([("time", np.float64)] + [(c, np.float64) for c in self.columns])
        # chunk by chunk into the result: no concatenated copy of the whole table
        data = np.empty(self.rows, dtype=dtype)
        chunks, last, last_rows = self._chunks, self._chunk, self._row
        if release:
            self._chunks, self._chunk, self._row = [], np.empty((0, len(self.columns) + 1)), 0
        start = 0
        for n in range(len(chunks)):
            rows = chunks[n][:last_rows] if chunks[n] is last else chunks[n]
            for i, name in enumerate(dtype.names):
                data[name][start:start + len(rows)] = rows[:, i]
            start += len(rows)
            if release:
                chunks[n] = rows = None     # the chunk's memory goes back now
        return data
