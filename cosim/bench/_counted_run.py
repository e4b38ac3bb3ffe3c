"""The run valgrind counts (:mod:`cosim.bench.instructions`): the compiled model's library
driven through its C API alone, so that the counted process imports nothing but ``ctypes``
and ``json`` (it is started as ``python -I -S <this file> <spec>``). The spec, JSON: the
``library``, the clock's ``half_period`` (VCD time units), the ``reset_cycles``, the bus
``writes`` that configure the workload (word address, data) and the ``cycles`` to run."""

import ctypes
import json
import sys


def main(spec):
    lib = ctypes.CDLL(spec["library"])
    void = ctypes.c_void_p
    lib.mic_create.argtypes, lib.mic_create.restype = [ctypes.c_uint64], void
    lib.mic_reset.argtypes, lib.mic_reset.restype = [void, ctypes.c_int], None
    lib.mic_bus_write.argtypes = [void, ctypes.c_uint32, ctypes.c_uint32]
    lib.mic_bus_write.restype = None
    lib.mic_run.argtypes = [void, ctypes.c_int64, ctypes.c_int64, void, void]
    lib.mic_run.restype = ctypes.c_int64
    lib.mic_n_axes.argtypes, lib.mic_n_axes.restype = [], ctypes.c_int
    handle = lib.mic_create(spec["half_period"])
    lib.mic_reset(handle, spec["reset_cycles"])
    for word, data in spec["writes"]:
        lib.mic_bus_write(handle, word, data)
    counts = (ctypes.c_int64 * (lib.mic_n_axes() * 8))()
    if lib.mic_run(handle, spec["cycles"], 0, None, counts):
        raise SystemExit("the model refused the run")


if __name__ == "__main__":
    main(json.loads(sys.argv[1]))
