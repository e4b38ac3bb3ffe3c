// C interface of the Verilated motion_ic model for cosim.engines.verilator (loaded with ctypes).
//
// Cycle convention (the one of cosim/engines/base.py): cycle n is the clock period that ends
// with the (n+1)-th rising edge after reset. Inputs applied "at cycle n" are on the pins
// during it and are sampled at its closing edge; the gates counted for cycle n are the ones
// seen during it, after its inputs were applied. One cycle is: inputs, clk = 0 and eval
// (skipped when no input changed, see below), read the gates, clk = 1 and the eval of the
// rising edge (without the logic of the input ports, see eval_edge).
//
// Built by cosim/engines/verilator.py with:
//   MIC_N_AXES   number of axes (sizes the leg-state counters)
//   MIC_CURRENT  1 when the IC has the current loop (the model then has a `current` port)
//   MIC_ADC_BITS width of one axis's current sample in `current`
//   MIC_TRACE    1 for the build made with --trace (waveform windows)
//   MIC_IK       1 when the IK unit is a model of its own (Vmotion_ic_ik), joined here to
//                the IC's `ik__*` ports; then MIC_IK_INPUTS(X) and MIC_IK_OUTPUTS(X) list
//                the unit's input and output ports as X(unit member, IC member)...
//   MIC_ENGINE   1 when the shared servo's datapaths (hdl.axis.ServoEngine) are a model of
//                their own (Vmotion_ic_engine), joined to the IC's `engine__*` ports as the
//                IK unit is to its `ik__*` ports (MIC_ENGINE_INPUTS(X), MIC_ENGINE_OUTPUTS(X))
//   MIC_QEP      1 when the axes' QEPs (hdl.qep.QEPBank) are a model of their own
//                (Vmotion_ic_qep), joined to the IC's `qep__*` ports likewise
//                (MIC_QEP_INPUTS(X), MIC_QEP_OUTPUTS(X))
//
// The IK unit as a model of its own: an idle unit is a large block of logic whose state no
// longer changes, and evaluating it every cycle doubles the cost of a cycle. Every unit port
// is taken from a register of the other model (the IC's `ik__*` outputs come from its bus
// registers, the unit's outputs are registers of the unit), so one cycle of the pair is: the
// unit's inputs set from the IC after the IC's clk = 0 eval, both models' edges, then the
// IC's `ik__*` inputs set from the unit. The unit is evaluated while it is awake; it falls
// asleep when a whole cycle left its state (every byte of the model) as it was with its
// inputs unchanged: the state is then a fixed point, and every further cycle with the same
// inputs would leave it as it is. A change of any input wakes it. So skipping it is exact.
// The servo engine is such a unit too: its datapaths run a few hundred cycles after each
// loop tick, and in between only a new position or command on its inputs wakes it, for the
// cycle that takes it in and the one that finds its state unchanged. The clk = 0 phase
// evaluates the IC and the awake units in turn until no port changes, so that a port that
// follows another within the cycle is exact too. The QEPs are such a unit as well: their
// state (synchronisers, glitch filters, counters) is a fixed point a few cycles after an
// encoder edge or a preset, and their pins come to them from the IC's encoder inputs.
//
// The IC's clk = 0 eval is skipped as well when no input of the IC changed since its last
// eval: the design has no logic on the falling edge and none that reads the clock as a
// value, so that eval would recompute the values the last one left and record only that
// the clock is low; the harness records that instead (the model's previous value of the
// clock, the one its rising-edge trigger compares with). The rising edge's eval, which
// follows a clk = 0 phase that left every input as the models last saw it, skips the
// logic of the input ports in every model (eval_edge). A trace build evaluates always.

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <type_traits>
#include <vector>

#include "Vmotion_ic.h"
#include "Vmotion_ic___024root.h"
#include "verilated.h"

// The clock loop evaluates a model with the generated `..___024root___eval` function that
// the public eval() calls, after the first eval() has initialised the model: eval() adds per
// call a flush of the model's thread message queue (a mutex; ~10 % of a cycle here), which a
// design without $display and with one thread never fills. Should a Verilator version rename
// the function, the build fails to link: it never runs a different model. A --trace build
// keeps eval(), which also marks the model's activity for the waveform dump.
void Vmotion_ic___024root___eval(Vmotion_ic___024root* vlSelf);
// What the model's trigger of the rising edge compares the clock with: its value at the
// model's last eval. Should a Verilator version rename it, the build fails to compile.
#define MIC_CLOCK_WAS_LOW(root) ((root)->__Vtrigprevexpr___TOP__clk__0 = 0)
// The rising edge is evaluated without the model's input-combinational ("ico") region,
// the logic of the input ports that ___eval recomputes first at every call: the harness
// changes an input only before a clk = 0 eval (encoder pins, bus cycles, currents, the
// reset, a unit's output), which computes that region with the inputs as they now are; the
// rising edge changes only the clock, which no logic reads as a value, so that region's
// values are the ones the last eval left. The edge then needs only ___eval's other two
// loops, the active and the NBA regions, by the same generated functions, which the
// declarations below name (a renaming Verilator fails the build, as for ___eval).
#define MIC_DECLARE_PHASES(root)                   \
    void root##___eval(root* vlSelf);              \
    bool root##___eval_phase__act(root* vlSelf);   \
    bool root##___eval_phase__nba(root* vlSelf);
MIC_DECLARE_PHASES(Vmotion_ic___024root)
#if MIC_TRACE
#define MIC_EVAL(model, root) (model).eval()
#define MIC_EVAL_EDGE(model, root) (model).eval()
#else
#define MIC_EVAL(model, root) root##___eval((model).rootp)
#define MIC_EVAL_EDGE(model, root) MIC_PHASES(root)::edge((model).rootp)
#endif
#define MIC_PHASES(root) \
    Phases<root, root##___eval, root##___eval_phase__act, root##___eval_phase__nba>
#if MIC_IK
#include "Vmotion_ic_ik.h"
#include "Vmotion_ic_ik___024root.h"
MIC_DECLARE_PHASES(Vmotion_ic_ik___024root)
#endif
#if MIC_ENGINE
#include "Vmotion_ic_engine.h"
#include "Vmotion_ic_engine___024root.h"
MIC_DECLARE_PHASES(Vmotion_ic_engine___024root)
#endif
#if MIC_QEP
#include "Vmotion_ic_qep.h"
#include "Vmotion_ic_qep___024root.h"
MIC_DECLARE_PHASES(Vmotion_ic_qep___024root)
#endif
#if MIC_TRACE
#include "verilated_vcd_c.h"
#endif

#define MIC_API extern "C" __attribute__((visibility("default")))

// Amaranth flattens the bus interface into `bus__address`...; Verilator escapes the double
// underscore of those names in its C++ members (so the IC's port of a unit's member
// `start` is `ik___05Fstart`: build.py's lists name both).
#define BUS(member) bus___05F##member

namespace {

constexpr int kWordBits = 32;
constexpr int kLegs = 2 * MIC_N_AXES;
constexpr int kLegStates = 4;   // index = high side | low side << 1
constexpr int kSettlePasses = 8;   // IC <-> IK unit evaluations of one clk = 0 phase, at most
constexpr uint32_t kConvergeLimit = 10000;   // Verilator's default --converge-limit

// ___eval of a model whose inputs are as they were at its last eval, clock aside (see the
// top of this file): its active and NBA loops, as ___eval runs them after the ico region.
// A function of its own, so that an instruction count can name it (cosim.bench.instructions).
template <typename Root, bool (*Act)(Root*), bool (*Nba)(Root*)>
__attribute__((noinline)) void eval_edge(Root* root) {
    uint32_t nba = 0;
    do {
        if (VL_UNLIKELY(++nba > kConvergeLimit)) {
            VL_FATAL_MT(__FILE__, __LINE__, "", "NBA region did not converge");
        }
        root->__VactIterCount = 0;
        do {
            if (VL_UNLIKELY(++root->__VactIterCount > kConvergeLimit)) {
                VL_FATAL_MT(__FILE__, __LINE__, "", "active region did not converge");
            }
        } while (Act(root));
    } while (Nba(root));
}

// A model's two evals: the whole one, and the rising edge's (eval_edge).
template <typename Root, void (*Eval)(Root*), bool (*Act)(Root*), bool (*Nba)(Root*)>
struct Phases {
    static void eval(Root* root) { Eval(root); }
    static void edge(Root* root) { eval_edge<Root, Act, Nba>(root); }
};

// Ports up to 64 bits are integers in the model, wider ones VlWide arrays of 32-bit words.
template <typename T>
inline void set_port(T& port, const uint32_t* words) {
    if constexpr (sizeof(T) <= sizeof(uint32_t)) {
        port = static_cast<T>(words[0]);
    } else {
        port = static_cast<T>(words[0]) | (static_cast<T>(words[1]) << kWordBits);
    }
}

template <std::size_t N>
inline void set_port(VlWide<N>& port, const uint32_t* words) {
    for (std::size_t i = 0; i < N; ++i) port[i] = words[i];
}

// One element of the edge schedule: numpy's aligned EDGE_DTYPE (cosim/engines/base.py).
struct Edge {
    int64_t cycle;
    int32_t axis;
    uint8_t pins;
};
static_assert(sizeof(Edge) == 16, "Edge must match the aligned EDGE_DTYPE");

// Copy `src` into `dst` (two ports of the same shape); true when `dst` changed.
template <typename T, typename U>
inline bool copy_port(T& dst, const U& src) {
    static_assert(std::is_same_v<T, U>, "the IC's ik__ port and the unit's differ in width");
    if (std::memcmp(&dst, &src, sizeof(T)) == 0) return false;
    std::memcpy(&dst, &src, sizeof(T));
    return true;
}

// Where a unit's inputs come from in the IC's model: the bytes of the IC's members that
// the unit takes, as spans of the model's state (members a few bytes apart merged into one
// span: Verilator lays the ports out by width, in the order they are declared), and those
// bytes as the last take saw them. While they are as they were, every input of the unit is
// as the last take set it (nothing else writes a unit's inputs), so a take need not copy
// port by port: a few comparisons of contiguous bytes stand for tens of ports.
struct Sources {
    static constexpr std::size_t kGap = 64;   // bytes between members that still merge
    std::vector<std::pair<std::size_t, std::size_t>> spans;   // offset, length
    std::vector<unsigned char> seen;
    bool ready = false;

    void add(const void* root, const void* member, std::size_t size) {
        const std::size_t at = static_cast<std::size_t>(
            static_cast<const unsigned char*>(member) - static_cast<const unsigned char*>(root));
        spans.emplace_back(at, size);
    }

    void finish() {
        std::sort(spans.begin(), spans.end());
        std::vector<std::pair<std::size_t, std::size_t>> merged;
        for (const auto& span : spans) {
            if (!merged.empty() && span.first <= merged.back().first + merged.back().second + kGap) {
                const std::size_t end = std::max(merged.back().first + merged.back().second,
                                                 span.first + span.second);
                merged.back().second = end - merged.back().first;
            } else {
                merged.push_back(span);
            }
        }
        spans = merged;
        std::size_t bytes = 0;
        for (const auto& span : spans) bytes += span.second;
        seen.assign(bytes, 0);
        ready = true;
    }

    bool same(const unsigned char* root) const {
        const unsigned char* copy = seen.data();
        for (const auto& span : spans) {
            if (std::memcmp(copy, root + span.first, span.second) != 0) return false;
            copy += span.second;
        }
        return true;
    }

    void store(const unsigned char* root) {
        unsigned char* copy = seen.data();
        for (const auto& span : spans) {
            std::memcpy(copy, root + span.first, span.second);
            copy += span.second;
        }
    }
};

// A model of its own joined to the IC port for port, and its sleep (see the top of this
// file): `Take` copies the unit's inputs from the IC, `Give` the unit's outputs to the IC,
// each true when a port changed; `Find` lists the IC's members that Take reads (Sources).
template <typename Model, typename Eval, bool (*Take)(Model&, Vmotion_ic&),
          bool (*Give)(Vmotion_ic&, Model&), void (*Find)(Sources&, Vmotion_ic&)>
struct Unit {
    Model model;
    bool awake = true;
    int64_t edges = 0;                 // edges evaluated since construction
    std::vector<unsigned char> last;   // the state after the previous edge
    Sources sources;                   // the IC's bytes the inputs come from

    explicit Unit(VerilatedContext* context) : model{context}, last(sizeof(*model.rootp)) {
        model.clk = 0;
        model.eval();   // the first through the public API: it initialises the model
    }

    void eval() {
#if MIC_TRACE
        model.eval();
#else
        Eval::eval(model.rootp);
#endif
    }

    // The rising edge's eval: the unit's inputs are the ones its clk = 0 eval took.
    void eval_edge() {
#if MIC_TRACE
        model.eval();
#else
        Eval::edge(model.rootp);
#endif
    }

    // Inputs from the IC; wakes the unit when one changed.
    void take(Vmotion_ic& ic) {
        const unsigned char* root = reinterpret_cast<const unsigned char*>(ic.rootp);
        if (sources.ready && sources.same(root)) return;
        if (!sources.ready) {
            Find(sources, ic);
            sources.finish();
        }
        if (Take(model, ic)) awake = true;
        sources.store(root);
    }

    // Outputs to the IC; true when one changed.
    bool give(Vmotion_ic& ic) { return Give(ic, model); }

    void settle(Vmotion_ic& ic) {
        take(ic);
        if (!awake) return;
        model.clk = 0;
        eval();
    }

    // The rising edge; true when an output, an input of the IC, changed.
    bool edge(Vmotion_ic& ic) {
        if (!awake) return false;
        model.clk = 1;
        eval_edge();
        ++edges;
        const unsigned char* now = reinterpret_cast<const unsigned char*>(model.rootp);
        if (std::memcmp(last.data(), now, last.size()) == 0) {
            awake = false;
        } else {
            std::memcpy(last.data(), now, last.size());
        }
        return give(ic);
    }

    void reset(bool high) {
        model.rst = high;
        awake = true;
    }
};

// The join of a unit: `Name` is the Unit of `Model`, whose Take and Give copy the ports the
// lists INPUTS and OUTPUTS name, each as X(the unit's member, the IC's member).
#define MIC_TAKE(unit_port, ic_port) changed |= copy_port(unit.unit_port, ic.ic_port);
#define MIC_GIVE(unit_port, ic_port) changed |= copy_port(ic.ic_port, unit.unit_port);
#define MIC_FIND(unit_port, ic_port) sources.add(ic.rootp, &ic.ic_port, sizeof(ic.ic_port));
#define MIC_JOIN(Name, Model, INPUTS, OUTPUTS)                            \
    inline bool Name##_take(Model& unit, Vmotion_ic& ic) {                \
        bool changed = false;                                             \
        INPUTS(MIC_TAKE)                                                  \
        return changed;                                                   \
    }                                                                     \
    inline bool Name##_give(Vmotion_ic& ic, Model& unit) {                \
        bool changed = false;                                             \
        OUTPUTS(MIC_GIVE)                                                 \
        return changed;                                                   \
    }                                                                     \
    inline void Name##_find(Sources& sources, Vmotion_ic& ic) {           \
        INPUTS(MIC_FIND)                                                  \
    }                                                                     \
    using Name = Unit<Model, MIC_PHASES(Model##___024root), Name##_take, Name##_give, \
                      Name##_find>;

// The units built, as X(member of the harness) for each: MIC_UNITS(X).
#if MIC_IK
MIC_JOIN(IKUnit, Vmotion_ic_ik, MIC_IK_INPUTS, MIC_IK_OUTPUTS)
#define MIC_IK_UNIT(X) X(ik)
#else
#define MIC_IK_UNIT(X)
#endif
#if MIC_ENGINE
MIC_JOIN(EngineUnit, Vmotion_ic_engine, MIC_ENGINE_INPUTS, MIC_ENGINE_OUTPUTS)
#define MIC_ENGINE_UNIT(X) X(engine)
#else
#define MIC_ENGINE_UNIT(X)
#endif
#if MIC_QEP
MIC_JOIN(QEPUnit, Vmotion_ic_qep, MIC_QEP_INPUTS, MIC_QEP_OUTPUTS)
#define MIC_QEP_UNIT(X) X(qep)
#else
#define MIC_QEP_UNIT(X)
#endif
#define MIC_UNITS(X) MIC_IK_UNIT(X) MIC_ENGINE_UNIT(X) MIC_QEP_UNIT(X)

// Tracing must be allowed before the model is built on the context. A model with public
// signals registers its scopes in the thread's context (Verilated::threadContextp(), which
// is the first context the thread used unless set), and its destructor erases them from
// the thread's context again: each harness makes its own the thread's context while its
// model is built and destroyed, so that two harnesses in one process (a closed loop and a
// benchmark's model) never erase a scope from a context that has gone.
struct Context : VerilatedContext {
    Context() {
        traceEverOn(MIC_TRACE);
        Verilated::threadContextp(this);
    }
};

struct Harness {
    Context context;
    Vmotion_ic model{&context};
#if MIC_IK
    IKUnit ik{&context};
#endif
#if MIC_ENGINE
    EngineUnit engine{&context};
#endif
#if MIC_QEP
    QEPUnit qep{&context};
#endif
#if MIC_TRACE
    VerilatedVcdC* vcd = nullptr;
#endif
    uint64_t half_period;   // VCD time units per half clock period
    int64_t cycle = 0;      // cycles since reset
    uint64_t edges = 0;     // rising edges since construction (VCD time base)
    uint8_t pins[3] = {0, 0, 0};   // a, b, z: one bit per axis
    // Leg-state counts are accumulated by runs: `gates` held from cycle `since` on.
    uint32_t gates = 0;
    int64_t since = 0;
    int64_t counts[kLegs][kLegStates];
    // An input of the IC changed since its last eval (see the top of this file).
    bool inputs_changed = true;

    explicit Harness(uint64_t half_period_time) : half_period(half_period_time) {
        std::memset(counts, 0, sizeof(counts));
        model.clk = 0;
        model.eval();
        settle_units();
    }

    // The units' clk = 0 phase: each takes its inputs from the IC and, awake, is evaluated;
    // while an output of one changes an input of the IC, the IC is evaluated again and the
    // units take from it again.
    void settle_units() {
#if MIC_IK || MIC_ENGINE || MIC_QEP
        for (int pass = 0;; ++pass) {
            bool changed = false;
#define MIC_SETTLE(unit)  \
    unit.settle(model);   \
    changed |= unit.awake && unit.give(model);
            MIC_UNITS(MIC_SETTLE)
#undef MIC_SETTLE
            if (!changed) break;
            if (pass == kSettlePasses) {
                VL_FATAL_MT(__FILE__, __LINE__, "", "IC and its units do not settle");
            }
            model.eval();
        }
#endif
    }

    void dump(uint64_t time) {
#if MIC_TRACE
        if (vcd) vcd->dump(time);
#else
        (void)time;
#endif
    }

    void flush() {
        for (int leg = 0; leg < kLegs; ++leg) {
            counts[leg][(gates >> (2 * leg)) & (kLegStates - 1)] += cycle - since;
        }
        since = cycle;
    }

    // The first half of a cycle: clk low, the inputs applied, the gates of this cycle seen.
    inline void settle() {
        model.clk = 0;
        if (inputs_changed || MIC_TRACE) {
            MIC_EVAL(model, Vmotion_ic___024root);
            inputs_changed = false;
        } else {
            MIC_CLOCK_WAS_LOW(model.rootp);
        }
        settle_units();
        dump(2 * edges * half_period);
        const uint32_t now = model.gates;
        if (now != gates) {
            flush();
            gates = now;
        }
    }

    // The rising edge that closes the cycle.
    inline void edge() {
        model.clk = 1;
        MIC_EVAL_EDGE(model, Vmotion_ic___024root);
#define MIC_EDGE(unit) if (unit.edge(model)) inputs_changed = true;
        MIC_UNITS(MIC_EDGE)
#undef MIC_EDGE
        dump((2 * edges + 1) * half_period);
        ++edges;
        ++cycle;
    }

    // One clock cycle with the inputs as they are now.
    inline void step() {
        settle();
        edge();
    }

    // The clock loop up to cycle `end`, with the edges [edges, last) (see mic_run). A
    // function of its own, so that an instruction count can name it
    // (cosim.bench.instructions).
    __attribute__((noinline)) void run_cycles(int64_t end, const Edge* edges,
                                              const Edge* const last) {
        for (;;) {
            if (edges != last && edges->cycle <= cycle) {
                do {
                    const uint8_t bit = static_cast<uint8_t>(1u << edges->axis);
                    for (int pin = 0; pin < 3; ++pin) {
                        if ((edges->pins >> pin) & 1) pins[pin] |= bit;
                        else pins[pin] &= static_cast<uint8_t>(~bit);
                    }
                    ++edges;
                } while (edges != last && edges->cycle <= cycle);
                apply_pins();
            }
            if (cycle == end) break;
            step();
        }
    }

    void apply_pins() {
        model.enc_a = pins[0];
        model.enc_b = pins[1];
        model.enc_z = pins[2];
        inputs_changed = true;
    }
};

}  // namespace

MIC_API int mic_n_axes() { return MIC_N_AXES; }
MIC_API int mic_has_current() { return MIC_CURRENT; }
MIC_API int mic_has_trace() { return MIC_TRACE; }

MIC_API void* mic_create(uint64_t half_period_time) {
    return new Harness(half_period_time);
}

MIC_API void mic_destroy(void* handle) {
    Harness* h = static_cast<Harness*>(handle);
#if MIC_TRACE
    if (h->vcd) {
        h->vcd->close();
        delete h->vcd;
    }
#endif
    Verilated::threadContextp(&h->context);
    h->model.final();
#define MIC_FINAL(unit) h->unit.model.final();
    MIC_UNITS(MIC_FINAL)
#undef MIC_FINAL
    delete h;
    Verilated::threadContextp(nullptr);   // not left pointing at the context just deleted
}

MIC_API int64_t mic_cycle(void* handle) { return static_cast<Harness*>(handle)->cycle; }

// Clock edges the IK unit's own model was evaluated at since construction (-1: the unit is
// inside the IC's model, or there is none).
MIC_API int64_t mic_ik_edges(void* handle) {
#if MIC_IK
    return static_cast<Harness*>(handle)->ik.edges;
#else
    (void)handle;
    return -1;
#endif
}

// Clock edges the servo engine's own model was evaluated at since construction (-1: the
// engine is inside the IC's model, or the IC has none).
MIC_API int64_t mic_engine_edges(void* handle) {
#if MIC_ENGINE
    return static_cast<Harness*>(handle)->engine.edges;
#else
    (void)handle;
    return -1;
#endif
}

// Clock edges the QEPs' own model was evaluated at since construction (-1: they are inside
// the IC's model).
MIC_API int64_t mic_qep_edges(void* handle) {
#if MIC_QEP
    return static_cast<Harness*>(handle)->qep.edges;
#else
    (void)handle;
    return -1;
#endif
}

// All inputs to 0, rst high for `cycles` cycles, then cycle 0 starts with rst low.
MIC_API void mic_reset(void* handle, int cycles) {
    Harness* h = static_cast<Harness*>(handle);
    std::memset(h->pins, 0, sizeof(h->pins));
    h->apply_pins();
    h->model.BUS(read) = 0;
    h->model.BUS(write) = 0;
    h->model.BUS(address) = 0;
    h->model.BUS(writedata) = 0;
#if MIC_CURRENT
    const uint32_t zero[(MIC_ADC_BITS * MIC_N_AXES + kWordBits - 1) / kWordBits] = {};
    set_port(h->model.current, zero);
#endif
    h->model.rst = 1;
    h->inputs_changed = true;
#define MIC_RESET(unit) h->unit.reset(true);
    MIC_UNITS(MIC_RESET)
#undef MIC_RESET
    for (int i = 0; i < cycles; ++i) h->step();
    h->model.rst = 0;
    h->inputs_changed = true;
#define MIC_RESET(unit) h->unit.reset(false);
    MIC_UNITS(MIC_RESET)
#undef MIC_RESET
    h->cycle = 0;
    h->since = 0;
    h->gates = h->model.gates;
    std::memset(h->counts, 0, sizeof(h->counts));
}

// Advance `n` cycles; edge k sets the pins of axis `edges[k].axis` to `edges[k].pins`
// (a | b << 1 | z << 2) from cycle `edges[k].cycle` on (sorted; past cycles apply at once,
// so with n = 0 they hold from the next cycle). `counts_out` (2 * n_axes * 4 int64)
// receives the leg-state counts since the last run. Returns 0; or, before simulating
// anything, k + 1 when edge k is out of order, at or after the end of the run, or names an
// axis or pins that do not exist (the caller words the error).
MIC_API int64_t mic_run(void* handle, int64_t n, int64_t n_edges, const Edge* edges,
                        int64_t* counts_out) {
    Harness* h = static_cast<Harness*>(handle);
    const int64_t end = h->cycle + n;
    for (int64_t k = 0; k < n_edges; ++k) {
        const Edge& e = edges[k];
        if ((k && e.cycle < edges[k - 1].cycle) || e.cycle >= end || e.axis < 0 ||
            e.axis >= MIC_N_AXES || (e.pins >> 3)) {
            return k + 1;
        }
    }
    h->run_cycles(end, edges, edges + n_edges);
    h->flush();
    std::memcpy(counts_out, h->counts, sizeof(h->counts));
    std::memset(h->counts, 0, sizeof(h->counts));
    return 0;
}

// One write: a single cycle with `write` high.
MIC_API void mic_bus_write(void* handle, uint32_t word_address, uint32_t data) {
    Harness* h = static_cast<Harness*>(handle);
    h->model.BUS(address) = word_address;
    h->model.BUS(writedata) = data;
    h->model.BUS(write) = 1;
    h->inputs_changed = true;
    h->step();
    h->model.BUS(write) = 0;
    h->inputs_changed = true;
}

// One read: `read` high for two cycles, data taken in the second, where waitrequest must be
// low. Returns 0, or -1 when waitrequest was still high (the data is then not valid).
MIC_API int mic_bus_read(void* handle, uint32_t word_address, uint32_t* data) {
    Harness* h = static_cast<Harness*>(handle);
    h->model.BUS(address) = word_address;
    h->model.BUS(read) = 1;
    h->inputs_changed = true;
    h->step();
    h->settle();
    const int status = h->model.BUS(waitrequest) ? -1 : 0;
    *data = h->model.BUS(readdata);
    h->edge();
    h->model.BUS(read) = 0;
    h->inputs_changed = true;
    return status;
}

// Current samples: MIC_ADC_BITS * n_axes bits packed into 32-bit words, held until changed.
MIC_API void mic_set_currents(void* handle, const uint32_t* words) {
#if MIC_CURRENT
    Harness* h = static_cast<Harness*>(handle);
    set_port(h->model.current, words);
    h->inputs_changed = true;
#else
    (void)handle;
    (void)words;
#endif
}

#if MIC_PGO_TRAIN
// The instrumented build of a profile-guided build: write the profile of the training run.
extern "C" void __gcov_dump(void);
MIC_API void mic_profile_dump() { __gcov_dump(); }
#endif

// Start a waveform window into `path`; returns 0, or -1 on a build without --trace.
MIC_API int mic_trace_open(void* handle, const char* path) {
#if MIC_TRACE
    Harness* h = static_cast<Harness*>(handle);
    if (h->vcd) return -1;
    h->vcd = new VerilatedVcdC;
    h->model.trace(h->vcd, 99);
    h->vcd->open(path);   // the next dump writes the whole state
    return 0;
#else
    (void)handle;
    (void)path;
    return -1;
#endif
}

MIC_API void mic_trace_close(void* handle) {
#if MIC_TRACE
    Harness* h = static_cast<Harness*>(handle);
    if (h->vcd) {
        h->vcd->close();
        delete h->vcd;
        h->vcd = nullptr;
    }
#else
    (void)handle;
#endif
}
