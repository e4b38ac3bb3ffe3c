"""The fast engine: the IC's Verilog compiled by Verilator into a shared library with a small
C++ harness (``harness.cpp``), driven through ctypes.

The clock loop runs inside the library: per cycle it applies the due encoder edges, evaluates
the model at clk = 0 (only when an input changed since its last eval: otherwise that eval
would leave every value as it is) and at clk = 1 and extends the leg-state run lengths, so
Python is met only once per :meth:`~cosim.engines.base.Engine.run`, ``write`` or ``read``
call.

An IC with an IK unit is compiled as two models joined by the harness port for port: the IC
without the unit, and the unit, which is evaluated only while its state still changes. An
idle unit is about as much logic as the five axes, so this nearly halves the cost of a cycle;
the outputs are those of the whole IC to the bit (the harness explains why; the engine tests
compare the two engines on IK sessions). With the shared servo its datapaths
(:class:`hdl.axis.ServoEngine`), idle between the loop ticks, are a third model that sleeps
likewise, and so are the axes' QEPs (:class:`hdl.qep.QEPBank`), idle between encoder edges.

The library is built and cached by :func:`cosim.engines.build.build`, profile-guided by
default; the engine tests run on these builds.
"""

import ctypes
import functools
import os

import numpy as np

from . import workload
from .base import ADC_BITS, LEG_STATES, LEGS, NATIVE_RUN, READ_CYCLES, RESET_CYCLES, \
    WRITE_CYCLES, Engine, EngineError
from .build import OPT_LEVELS, TIME_PER_SECOND, build


__all__ = ["VerilatorEngine"]


def _train(ic, library):
    """Run the training workload on the instrumented ``library`` and write its profile (the
    ``train`` of a profile-guided :func:`~.build.build`)."""
    engine = VerilatorEngine(ic, _library=library)
    try:
        workload.train(engine)
        engine._lib.mic_profile_dump()
    finally:
        engine.close()


_VOID = ctypes.c_void_p
_SIGNATURES = {
    "mic_n_axes": ([], ctypes.c_int),
    "mic_has_current": ([], ctypes.c_int),
    "mic_has_trace": ([], ctypes.c_int),
    "mic_create": ([ctypes.c_uint64], _VOID),
    "mic_destroy": ([_VOID], None),
    "mic_cycle": ([_VOID], ctypes.c_int64),
    "mic_ik_edges": ([_VOID], ctypes.c_int64),
    "mic_engine_edges": ([_VOID], ctypes.c_int64),
    "mic_qep_edges": ([_VOID], ctypes.c_int64),
    "mic_reset": ([_VOID, ctypes.c_int], None),
    "mic_run": ([_VOID, ctypes.c_int64, ctypes.c_int64, _VOID, _VOID], ctypes.c_int64),
    "mic_bus_write": ([_VOID, ctypes.c_uint32, ctypes.c_uint32], None),
    "mic_bus_read": ([_VOID, ctypes.c_uint32, ctypes.POINTER(ctypes.c_uint32)], ctypes.c_int),
    "mic_set_currents": ([_VOID, _VOID], None),
    "mic_trace_open": ([_VOID, ctypes.c_char_p], ctypes.c_int),
    "mic_trace_close": ([_VOID], None),
}


def pgo_default():
    """Whether engines build profile-guided when not told: ``$MOTION_IC_PGO`` is not ``0``.

    Raises
    ------
    EngineError
        If ``$MOTION_IC_PGO`` is set to something other than ``0`` or ``1``.
    """
    value = os.environ.get("MOTION_IC_PGO", "1")
    if value not in ("0", "1"):
        raise EngineError(f"MOTION_IC_PGO must be 0 (no profile) or 1 (profile-guided), "
                          f"not {value!r}")
    return value == "1"


@functools.cache
def _load(path):
    library = ctypes.CDLL(str(path))
    for name, (argtypes, restype) in _SIGNATURES.items():
        function = getattr(library, name)
        function.argtypes, function.restype = argtypes, restype
    return library


class VerilatorEngine(Engine):
    """The IC compiled by Verilator, run by a C++ loop (see :class:`~.base.Engine`).

    Parameters
    ----------
    ic, vcd, cache_dir
        As for :class:`~cosim.engines.base.Engine`. With ``vcd`` (a path or True) the engine
        loads the separate ``--trace`` build, which :meth:`vcd` windows need; without it
        :meth:`vcd` raises :class:`~.base.EngineError`.
    opt : str
        C++ optimisation level of the model, one of :data:`~.build.OPT_LEVELS`.
    pgo : bool or None
        Build the model profile-guided (see :func:`~.build.build`). None (the default)
        follows ``$MOTION_IC_PGO``: profile-guided unless it is ``0``, which builds in
        about two thirds of the time a model some 11 % slower (the test suite's choice).
    split_ik : bool
        Run the IK unit as a model of its own that sleeps at rest (default; see
        :func:`~.build.build`).
    split_engine : bool
        With ``split_ik`` and the shared servo: run the servo's datapaths
        (:class:`hdl.axis.ServoEngine`) as a model of their own that sleeps between loop
        ticks (default).
    split_qep : bool
        With ``split_ik``: run the axes' QEPs (:class:`hdl.qep.QEPBank`) as a model of
        their own that sleeps between encoder edges (default).
    split_controls : bool
        With ``split_engine`` and ``split_qep``: run the axes' logic but their QEPs and PWM
        channels in the servo's model (:class:`hdl.axis.ServoUnit`), which sleeps as the
        datapaths alone do (default); False keeps it in the IC's model.

    Raises
    ------
    EngineUnavailable
        If Verilator or the C++ compiler is missing.
    EngineError
        If the build fails.
    """

    name = "verilator"

    def __init__(self, ic, *, vcd=None, cache_dir=None, opt=OPT_LEVELS[0], pgo=None,
                 split_ik=True, split_engine=True, split_qep=True, split_controls=True,
                 _library=None):
        super().__init__(ic, vcd=vcd, cache_dir=cache_dir)
        if pgo is None:
            pgo = pgo_default()
        self._trace = vcd is not None and vcd is not False
        self._library_path = _library or build(ic, trace=self._trace, opt=opt,
                                               train=_train if pgo else None,
                                               split_ik=split_ik, split_engine=split_engine,
                                               split_qep=split_qep,
                                               split_controls=split_controls,
                                               cache_dir=self._cache_dir)
        self._lib = _load(self._library_path)
        built = (self._lib.mic_n_axes(), bool(self._lib.mic_has_current()),
                 bool(self._lib.mic_has_trace()))
        wanted = (ic.n_axes, ic.current_loop, self._trace)
        if built != wanted:
            raise EngineError(f"{self._library_path} was built for (n_axes, current_loop, "
                              f"trace) = {built}, not {wanted}")
        half_period = round(TIME_PER_SECOND / (2 * ic.clk_freq))
        self._handle = self._lib.mic_create(half_period)
        self._data_word = ctypes.c_uint32()
        # The closed loop calls run() every quantum: its buffer and the cycle count are kept
        # here, so that a call costs one crossing into the library.
        self._cycle = self._lib.mic_cycle(self._handle)
        self._counts = np.empty(self.n_axes * LEGS * len(LEG_STATES), dtype=np.int64)
        self._counts_address = self._counts.ctypes.data
        self._native = None
        # The `current` port as the model stores it: little-endian 32-bit words.
        words = np.dtype("<u4")
        self._current_words = np.zeros(-(-ADC_BITS * ic.n_axes // (8 * words.itemsize)),
                                       dtype=words)
        self._start(vcd)

    @property
    def library(self):
        """Path of the loaded shared library (inside the cache)."""
        return self._library_path

    @property
    def cycle(self):
        return self._cycle

    def native_run(self):
        """``(function, handle)``: the model's ``mic_run(handle, cycles, n_edges, edges,
        counts_out)`` as a ctypes function of integer arguments (the pointers as addresses),
        which a numba loop can call, and the model's handle. The loop reports the cycles it
        ran to :meth:`native_advanced`; the counts it gets are since the previous run, as
        :meth:`run` returns them."""
        self._check_open()
        if self._native is None:
            self._native = NATIVE_RUN(ctypes.cast(self._lib.mic_run, ctypes.c_void_p).value)
        return self._native, self._handle

    def native_advanced(self, cycles):
        """A compiled loop ran ``cycles`` cycles through :meth:`native_run`."""
        self._cycle += cycles

    @property
    def ik_edges(self):
        """Clock edges at which the IK unit's own model was evaluated since construction
        (it sleeps while at rest), or None when the unit is inside the IC's model (a
        ``--trace`` build) or the IC has none."""
        self._check_open()    # a closed model's handle is gone
        edges = self._lib.mic_ik_edges(self._handle)
        return None if edges < 0 else edges

    @property
    def engine_edges(self):
        """Clock edges at which the servo engine's own model was evaluated since
        construction (it sleeps between its loops' evaluations while its inputs hold), or
        None when the engine is inside the IC's model or the IC has none."""
        self._check_open()    # a closed model's handle is gone
        edges = self._lib.mic_engine_edges(self._handle)
        return None if edges < 0 else edges

    @property
    def qep_edges(self):
        """Clock edges at which the QEPs' own model was evaluated since construction (it
        sleeps while the pins and its inputs from the bus hold), or None when the QEPs are
        inside the IC's model."""
        self._check_open()    # a closed model's handle is gone
        edges = self._lib.mic_qep_edges(self._handle)
        return None if edges < 0 else edges

    def _reset(self):
        self._lib.mic_reset(self._handle, RESET_CYCLES)
        self._cycle = self._lib.mic_cycle(self._handle)

    def _write(self, word, data):
        self._lib.mic_bus_write(self._handle, word, data)
        self._cycle += WRITE_CYCLES

    def _read(self, word):
        status = self._lib.mic_bus_read(self._handle, word, ctypes.byref(self._data_word))
        self._cycle += READ_CYCLES
        return None if status else self._data_word.value

    _checks_edges = True

    def _run(self, cycles, edges):
        n_edges = len(edges)
        bad = self._lib.mic_run(self._handle, cycles, n_edges,
                                edges.ctypes.data if n_edges else None, self._counts_address)
        if bad:
            self._edges(edges, self._cycle + cycles)      # raises, naming what is wrong
            raise EngineError(f"edges: the model refused edge {bad - 1} "
                              f"({edges[bad - 1]}) of this run")
        self._cycle += cycles
        return self._counts.copy()

    def _set_currents(self, packed):
        words = self._current_words
        words[:] = np.frombuffer(packed.to_bytes(words.nbytes, "little"), dtype=words.dtype)
        self._lib.mic_set_currents(self._handle, self._current_words.ctypes.data)

    def _vcd_open(self, path):
        if not self._trace:
            raise EngineError(f"vcd({str(path)!r}): this Verilator engine was built without "
                              f"waveforms; construct it with vcd=True (or a path)")
        if self._lib.mic_trace_open(self._handle, os.fsencode(path)):
            raise EngineError(f"vcd({str(path)!r}): the model has no --trace support")

    def _vcd_close(self):
        self._lib.mic_trace_close(self._handle)

    def _close(self):
        self._lib.mic_destroy(self._handle)
        self._handle = None
