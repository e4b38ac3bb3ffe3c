"""The fast engine: the IC's Verilog compiled by Verilator into a shared library with a small
C++ harness (``harness.cpp``), driven through ctypes.

The clock loop runs inside the library: per cycle it applies the due encoder edges, evaluates
the model at clk = 0 and clk = 1 and extends the leg-state run lengths, so Python is met only
once per :meth:`~cosim.engines.base.Engine.run`, ``write`` or ``read`` call.

An IC with an IK unit is compiled as two models joined by the harness port for port: the IC
without the unit, and the unit, which is evaluated only while its state still changes. An
idle unit is about as much logic as the five axes, so this nearly halves the cost of a cycle;
the outputs are those of the whole IC to the bit (the harness explains why; the engine tests
compare the two engines on IK sessions).

Builds are cached in ``<cache>/verilator/<key>/`` (``<cache>`` from
:func:`cosim.engines.base.cache_root`), where ``key`` hashes the Verilog text, the harness
source, every build flag and the Verilator and compiler versions; a second engine of the
same design loads the library without compiling. A build made with ``--trace`` (for
waveforms) is a separate entry.

Builds are profile-guided by default: the model is compiled with gcc's instrumentation, runs
a fixed training workload (:func:`cosim.engines.workload.train`, the benchmarks'), and is
compiled again with the profile. Only the machine code's layout and inlining change, not
what it computes; the engine tests run on these builds.
"""

import ctypes
import functools
import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

import numpy as np
from amaranth.lib.wiring import In, Out

from cosim import toolchain
from hdl.verilog import Design, convert_with_header

from . import workload
from .base import ADC_BITS, LEG_STATES, LEGS, READ_CYCLES, RESET_CYCLES, WRITE_CYCLES, \
    Engine, EngineError, EngineUnavailable, cache_root


__all__ = ["VerilatorEngine", "build", "check_tools", "OPT_LEVELS", "TOP"]


#: Module name of the IC in the generated Verilog (and ``V<TOP>`` in C++).
TOP = "motion_ic"
#: Module name of the IK unit when it is built as a model of its own.
IK_TOP = "motion_ic_ik"
#: Compiler optimisation levels the model may be built with (the first is the default: the
#: faster of the two on this design, see benchmarks/bench_engines.py).
OPT_LEVELS = ("-O3", "-Os")
#: Fixed Verilog header command, so that the text (and the cache key) depends on the design
#: alone.
_COMMAND = "cosim.engines.VerilatorEngine"
_HARNESS = Path(__file__).with_name("harness.cpp")
_LIBRARY = "libmotion_ic.so"
#: Verilator options of every build. The generated Verilog gives every register an initial
#: value and holds no assertions, so fast X handling and --noassert change nothing.
_VERILATOR_FLAGS = ("--cc", "--timescale", "1ps/1ps",
                    "--x-assign", "fast", "--x-initial", "fast", "--noassert",
                    *toolchain.VERILATOR_WARNINGS)
#: VCD time units (ps, as --timescale says) per second.
_TIME_PER_SECOND = 10 ** 12
_BUILD_JOBS = str(os.cpu_count() or 1)


def check_tools():
    """The Verilator and C++ compiler :class:`~cosim.toolchain.Tool`; raises
    :class:`~.base.EngineUnavailable` naming the one that is missing."""
    verilator, cxx = toolchain.verilator(), toolchain.cxx()
    for tool in (verilator, cxx):
        if not tool.found:
            raise EngineUnavailable(f"the Verilator engine needs {tool.name}: {tool.reason}")
    return verilator, cxx


@functools.cache
def _version(path):
    result = subprocess.run([path, "--version"], capture_output=True, text=True, check=False)
    return (result.stdout or result.stderr).strip().splitlines()[0]


def _ik_wiring(ic):
    """The IK unit's port names, as (inputs, outputs) of the unit."""
    members = ic.ik.signature.members
    inputs = [name for name, member in members.items() if member.flow == In]
    outputs = [name for name, member in members.items() if member.flow == Out]
    return inputs, outputs


@functools.cache
def _gcc_version(path):
    """Major, minor... of a g++ at ``path``, or () for another compiler."""
    result = subprocess.run([path, "-dumpfullversion", "-dumpversion"], capture_output=True,
                            text=True, check=False)
    if "clang" in _version(path).lower() or result.returncode:
        return ()
    try:
        return tuple(int(part) for part in result.stdout.strip().split("."))
    except ValueError:
        return ()


def _build_plan(ic, *, trace, opt, split_ik=True):
    """Everything a build depends on: the Verilog text of each model (``{module: text}``)
    and the commands' flags.

    An IC with an IK unit is built as two models, the IC without the unit
    (:meth:`hdl.top.MotionIC.without_ik`) and the unit, which the harness evaluates only
    while it is not at rest (see ``harness.cpp``); a ``--trace`` build keeps the IC whole,
    so that its waveforms hold the unit too.
    """
    if opt not in OPT_LEVELS:
        raise ValueError(f"opt must be one of {OPT_LEVELS}, not {opt!r}")
    split = split_ik and ic.ik is not None and not trace
    sources = {TOP: convert_with_header(
        Design(TOP, ic.without_ik() if split else ic, ic.parameters), command=_COMMAND)}
    ik_flags = ["-DMIC_IK=0"]
    if split:
        sources[IK_TOP] = convert_with_header(
            Design(IK_TOP, ic.ik, {"robot": ic.robot.name}), command=_COMMAND)
        inputs, outputs = _ik_wiring(ic)
        ik_flags = ["-DMIC_IK=1",
                    "-DMIC_IK_INPUTS(X)=" + " ".join(f"X({name})" for name in inputs),
                    "-DMIC_IK_OUTPUTS(X)=" + " ".join(f"X({name})" for name in outputs)]
    verilator_flags = [*_VERILATOR_FLAGS, *(["--trace"] if trace else []),
                       *toolchain.VERILATOR_MAKEFLAGS,
                       "-MAKEFLAGS", f"OPT_FAST={opt} OPT_GLOBAL={opt}",
                       "-CFLAGS", "-fPIC"]
    harness_flags = [opt, "-std=c++17", "-fPIC", "-shared",
                     f"-DMIC_N_AXES={ic.n_axes}", f"-DMIC_CURRENT={int(ic.current_loop)}",
                     f"-DMIC_ADC_BITS={ADC_BITS}", *ik_flags,
                     f"-DMIC_TRACE={int(trace)}", f"-DVM_TRACE={int(trace)}"]
    # The model's static libraries stay private to this library, so two designs loaded in
    # one process never resolve each other's Verilated symbols.
    link_flags = ["-Wl,--exclude-libs,ALL", "-pthread"]
    return sources, verilator_flags, harness_flags, link_flags


def build(ic, *, trace=False, opt=OPT_LEVELS[0], pgo=False, split_ik=True, cache_dir=None):
    """The compiled library of ``ic``, from the cache or built now.

    Parameters
    ----------
    ic : hdl.top.MotionIC
    trace : bool
        Build with ``--trace`` (waveform windows).
    opt : str
        C++ optimisation level, one of :data:`OPT_LEVELS`.
    pgo : bool
        Profile-guided: build instrumented, run :func:`~.workload.train` on it, build again
        with the profile (about 1.5 times the build time; the model measured 11 % faster).
        Needs g++ >= 10 (another compiler builds without); not for a ``trace`` build, which
        is for waveforms, not speed.
    split_ik : bool
        Build the IK unit as a model of its own (see the module docstring); False keeps the
        IC whole, as a trace build does.
    cache_dir : path or None
        Cache root (default :func:`cosim.engines.base.cache_root`).

    Returns
    -------
    pathlib.Path
        The shared library.

    Raises
    ------
    EngineUnavailable
        If Verilator or the C++ compiler is missing.
    EngineError
        If the build fails (the message names the log).
    """
    verilator, cxx = check_tools()
    # The profile flags are gcc's: another compiler builds without a profile.
    pgo = pgo and not trace and _gcc_version(cxx.path) >= (10,)
    sources, verilator_flags, harness_flags, link_flags = _build_plan(ic, trace=trace, opt=opt,
                                                                      split_ik=split_ik)
    key_source = json.dumps({
        "verilog": sources, "harness": _HARNESS.read_text(),
        "verilator_flags": verilator_flags, "harness_flags": harness_flags,
        "link_flags": link_flags, "verilator": _version(verilator.path),
        "verilator_package": metadata.version("verilator"), "cxx": _version(cxx.path),
        **({"pgo": workload.TRAINING} if pgo else {}),
    }, sort_keys=True)
    key = hashlib.sha256(key_source.encode()).hexdigest()[:16]
    root = (Path(cache_dir) if cache_dir is not None else cache_root()) / "verilator"
    final = root / key
    if (final / _LIBRARY).exists():
        return final / _LIBRARY

    # Build beside the entry and move it in whole, so that a reader never sees half a build
    # and two processes building the same key do not interfere.
    work = root / f"{key}.tmp{os.getpid()}"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    log = work / "build.log"
    what = (f"{ic.n_axes}-axis IC" + (" and its IK unit" if len(sources) > 1 else "")
            + (" with --trace" if trace else ""))
    print(f"building Verilator model of the {what} (one-time, cached in {final})...",
          file=sys.stderr, flush=True)
    start = time.perf_counter()
    include = Path(os.environ["VERILATOR_ROOT"]) / "include"
    objs = [work / f"obj_{module}" for module in sources]
    for module, text in sources.items():
        (work / f"{module}.v").write_text(text)

    def commands(extra):
        cflags = [flag for option in extra for flag in ("-CFLAGS", option)]
        out = [[verilator.path, "--build", "-j", _BUILD_JOBS, *verilator_flags, *cflags,
                "--top-module", module, str(work / f"{module}.v"), "-Mdir", str(obj)]
               for module, obj in zip(sources, objs)]
        out.append([
            cxx.path, *harness_flags, *extra, *(f"-I{obj}" for obj in objs), f"-I{include}",
            f"-I{include / 'vltstd'}", str(_HARNESS),
            *(str(obj / f"V{module}__ALL.a") for obj, module in zip(objs, sources)),
            str(objs[0] / "libverilated.a"), *link_flags, "-o", str(work / _LIBRARY)])
        return out

    with open(log, "w") as out:
        def run(command_list):
            for command in command_list:
                out.write(" ".join(command) + "\n")
                out.flush()
                result = subprocess.run(command, stdout=out, stderr=subprocess.STDOUT,
                                        check=False)
                if result.returncode:
                    tail = log.read_text()[-2000:]
                    raise EngineError(f"Verilator build failed ({Path(command[0]).name} "
                                      f"exited with {result.returncode}); log in {log}:\n"
                                      f"{tail}")

        if pgo:
            profile = work / "profile"
            print("  1/3 instrumented build", file=sys.stderr, flush=True)
            run(commands([f"-fprofile-generate={profile}", "-DMIC_PGO_TRAIN=1"]))
            out.write(f"training run: {workload.TRAINING}\n")
            out.flush()
            print("  2/3 training run", file=sys.stderr, flush=True)
            _train(ic, work / _LIBRARY)
            print("  3/3 build with the profile", file=sys.stderr, flush=True)
            for obj in objs:
                shutil.rmtree(obj)
            (work / _LIBRARY).unlink()
            run(commands([f"-fprofile-use={profile}", "-fprofile-partial-training",
                          "-Wno-missing-profile"]))
            shutil.rmtree(profile)
        else:
            run(commands([]))
    for obj in objs:
        shutil.rmtree(obj)
    if final.exists() and not (final / _LIBRARY).exists():
        shutil.rmtree(final)     # left over from an interrupted clean-up
    try:
        work.rename(final)
    except OSError:
        # Another process finished the same build first: use its copy.
        shutil.rmtree(work, ignore_errors=True)
    print(f"Verilator model built in {time.perf_counter() - start:.1f} s", file=sys.stderr,
          flush=True)
    return final / _LIBRARY


def _train(ic, library):
    """Run the training workload on the instrumented ``library`` and write its profile."""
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
    "mic_reset": ([_VOID, ctypes.c_int], None),
    "mic_run": ([_VOID, ctypes.c_int64, ctypes.c_int64, _VOID, _VOID], ctypes.c_int64),
    "mic_bus_write": ([_VOID, ctypes.c_uint32, ctypes.c_uint32], None),
    "mic_bus_read": ([_VOID, ctypes.c_uint32, ctypes.POINTER(ctypes.c_uint32)], ctypes.c_int),
    "mic_set_currents": ([_VOID, _VOID], None),
    "mic_trace_open": ([_VOID, ctypes.c_char_p], ctypes.c_int),
    "mic_trace_close": ([_VOID], None),
}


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
        C++ optimisation level of the model, one of :data:`OPT_LEVELS`.
    pgo : bool
        Build the model profile-guided (default; see :func:`build`).
    split_ik : bool
        Run the IK unit as a model of its own that sleeps at rest (default; see
        :func:`build`).

    Raises
    ------
    EngineUnavailable
        If Verilator or the C++ compiler is missing.
    EngineError
        If the build fails.
    """

    name = "verilator"

    def __init__(self, ic, *, vcd=None, cache_dir=None, opt=OPT_LEVELS[0], pgo=True,
                 split_ik=True, _library=None):
        super().__init__(ic, vcd=vcd, cache_dir=cache_dir)
        self._trace = vcd is not None and vcd is not False
        self._library_path = _library or build(ic, trace=self._trace, opt=opt, pgo=pgo,
                                               split_ik=split_ik, cache_dir=self._cache_dir)
        self._lib = _load(self._library_path)
        built = (self._lib.mic_n_axes(), bool(self._lib.mic_has_current()),
                 bool(self._lib.mic_has_trace()))
        wanted = (ic.n_axes, ic.current_loop, self._trace)
        if built != wanted:
            raise EngineError(f"{self._library_path} was built for (n_axes, current_loop, "
                              f"trace) = {built}, not {wanted}")
        half_period = round(_TIME_PER_SECOND / (2 * ic.clk_freq))
        self._handle = self._lib.mic_create(half_period)
        self._data_word = ctypes.c_uint32()
        # The closed loop calls run() every quantum: its buffer and the cycle count are kept
        # here, so that a call costs one crossing into the library.
        self._cycle = self._lib.mic_cycle(self._handle)
        self._counts = np.empty(self.n_axes * LEGS * len(LEG_STATES), dtype=np.int64)
        self._counts_address = self._counts.ctypes.data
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

    @property
    def ik_edges(self):
        """Clock edges at which the IK unit's own model was evaluated since construction
        (it sleeps while at rest), or None when the unit is inside the IC's model (a
        ``--trace`` build) or the IC has none."""
        edges = self._lib.mic_ik_edges(self._handle)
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
