// C interface to the Verilated peripheral, loaded from Python with ctypes (sim/verilator/__init__.py).
// The model has no reset (_without_reset in sim/verilator/__init__.py; built with -DRESET, it
// has one, held low): it starts from its registers' initial values. Inputs change only between clock cycles: an event scheduled for
// cycle n is applied before the rising edge of cycle n, as the Amaranth backend applies it.
//
// Built with -DFAST_FORWARD (from a Peripheral(fast_forward=True)), sim_run jumps over the
// cycles in which only counters change: when the peripheral says it is quiet (ff_quiet),
// one clock edge stands for as many cycles as its ff_span allows, up to the cycle before
// the next input event or the end of the run (see soc/peripheral.py). Bus accesses are
// always simulated cycle by cycle.
#include <cstdint>
#include "Vperipheral.h"
#include "Vperipheral___024root.h"
#include "verilated.h"
#include "events.h"
#ifdef TRACE
#include "verilated_vcd_c.h"
#endif

// Verilator escapes the "__" of Amaranth's port names (WB(adr)) as "___05F".
#define WB(member) bus___05F##member

struct Sim {
    VerilatedContext ctx;
    Vperipheral *top;
    uint64_t cycle = 0;
    Events events;
    uint64_t skipped = 0;             // cycles left out by the fast-forward
    bool settled = true;              // no input has changed since the last eval()
#ifdef TRACE
    VerilatedVcdC *vcd = nullptr;     // built with -DTRACE: a VCD of every signal, each half cycle
    uint64_t half_ps = 0;
#endif
};

static void dump(Sim *s, uint64_t half) {
#ifdef TRACE
    if (s->vcd) s->vcd->dump(half * s->half_ps);
#endif
}

// The falling edge's eval() (clk 0) does nothing that the rising edge's does not redo: the
// model's only trigger is clk's rising edge, and its input-combinational logic is evaluated
// again, from the same inputs, at the start of every eval(). What that eval() leaves behind
// is Verilator's record of clk's previous value, which makes the next eval() see the rising
// edge; a tick sets that record instead and evaluates once a cycle (the bare clock loop
// 1.1 × as fast, on top of -fno-semantic-interposition; same records). The record is a member of the
// generated model (Verilator 5's __Vtrigprevexpr___TOP__clk__0); a Verilator that names it
// otherwise gets the second eval() (the overload below), not a build error. Tracing keeps
// it, for the falling edge's dump. Leaps (fast-forward) keep it when an input has changed:
// they read ff_quiet, input-combinational, between the two (leap).
template <class Root>
static auto falling_edge(Vperipheral *top, Root *root, int) -> decltype(root->__Vtrigprevexpr___TOP__clk__0, void()) {
    root->__Vtrigprevexpr___TOP__clk__0 = 0;
    (void)top;
}
template <class Root>
static void falling_edge(Vperipheral *top, Root *, long) { top->eval(); }

static void tick(Sim *s) {
    s->events.apply(s->top, s->cycle);
    s->top->clk = 0;
#ifdef TRACE
    s->top->eval();
    dump(s, 2 * s->cycle);
#else
    falling_edge(s->top, s->top->rootp, 0);
#endif
    s->top->clk = 1;
    s->top->eval();
    dump(s, 2 * s->cycle + 1);
    s->cycle++;
    s->settled = true;
}

#ifdef FAST_FORWARD
// One clock edge that stands for as many cycles as may be left out before `limit` (at
// least one cycle, the one of this edge).
//
// ff_quiet is input-combinational: the falling edge's eval() makes it follow the inputs of
// this cycle. If none has changed since the last eval() (no event now, no bus access or
// ff_skip put back since), that eval() would leave it as it is (an eval() settles all of
// the model's logic), and the leap goes without it, as a tick does (falling_edge).
static void leap(Sim *s, uint64_t limit) {
    bool changed = s->events.apply(s->top, s->cycle);
    s->top->clk = 0;
    if (changed || !s->settled) s->top->eval();
    else falling_edge(s->top, s->top->rootp, 0);
    uint64_t gap = 0;
    if (s->top->ff_quiet) {
        gap = s->events.next_before(limit) - s->cycle - 1;              // the event's cycle is simulated
        if (gap > s->top->ff_span) gap = s->top->ff_span;
    }
    s->top->ff_skip = static_cast<uint32_t>(gap);
    s->top->clk = 1;
    s->top->eval();
    s->top->ff_skip = 0;
    s->settled = gap == 0;
    s->cycle += 1 + gap;
    s->skipped += gap;
}
#else
static void leap(Sim *s, uint64_t) { tick(s); }
#endif

extern "C" {

void *sim_new(unsigned channels) {
    Sim *s = new Sim();
    s->top = new Vperipheral(&s->ctx);
    s->events.channels = channels;
    s->top->clk = 0;
#ifdef RESET
    s->top->rst = 0;                  // a model with its reset port (build_library(reset=True))
#endif
    s->top->rx = 0;
    s->top->trigger = 0;
#ifdef FAST_FORWARD
    s->top->ff_skip = 0;
#endif
    s->top->WB(cyc) = 0;
    s->top->WB(stb) = 0;
    s->top->eval();
    return s;
}

void sim_free(void *p) {
    Sim *s = static_cast<Sim *>(p);
    s->top->final();
#ifdef TRACE
    if (s->vcd) { s->vcd->close(); delete s->vcd; }
#endif
    delete s->top;
    delete s;
}

void sim_load(void *p, const uint64_t *cycles, const uint32_t *levels, uint64_t n) {
    static_cast<Sim *>(p)->events.load(cycles, levels, n);
}

uint64_t sim_cycle(void *p) { return static_cast<Sim *>(p)->cycle; }

uint64_t sim_skipped(void *p) { return static_cast<Sim *>(p)->skipped; }

// Start a VCD of every signal (a library built with -DTRACE), the clock period being
// 2 * half_ps picoseconds; 0 if this library cannot trace.
int sim_trace(void *p, const char *path, uint64_t half_ps) {
#ifdef TRACE
    Sim *s = static_cast<Sim *>(p);
    s->ctx.traceEverOn(true);
    s->vcd = new VerilatedVcdC;
    s->top->trace(s->vcd, 99);
    s->vcd->set_time_unit("1ps");
    s->vcd->set_time_resolution("1ps");
    s->vcd->open(path);
    s->half_ps = half_ps;
    return 1;
#else
    (void)p; (void)path; (void)half_ps;
    return 0;
#endif
}

int sim_irq(void *p) { return static_cast<Sim *>(p)->top->irq; }

// Run until `limit` cycles have passed in all, or (if stop_on_irq) the interrupt is high.
// Returns 1 if it stopped on the interrupt.
int sim_run(void *p, uint64_t limit, int stop_on_irq) {
    Sim *s = static_cast<Sim *>(p);
    while (s->cycle < limit) {
        if (stop_on_irq && s->top->irq) return 1;
        leap(s, limit);
    }
    return stop_on_irq && s->top->irq;
}

// One Wishbone access, as soc.cpu.WishboneMaster makes it: strobe, tick until ACK or ERR.
// Returns the data; *err is set on ERR; *cycles gets the cycles the access took.
uint32_t sim_bus(void *p, uint32_t adr, int we, uint32_t dat_w, int *err, uint64_t *cycles) {
    Sim *s = static_cast<Sim *>(p);
    Vperipheral *t = s->top;
    t->WB(adr) = adr;
    t->WB(we) = we;
    t->WB(dat_w) = dat_w;
    t->WB(sel) = 0xF;
    t->WB(cyc) = 1;
    t->WB(stb) = 1;
    uint64_t n = 0;
    do {
        tick(s);
        n++;
    } while (!t->WB(ack) && !t->WB(err));
    *err = t->WB(err);
    uint32_t data = t->WB(dat_r);
    t->WB(cyc) = 0;
    t->WB(stb) = 0;
    s->settled = false;
    *cycles = n;
    return data;
}

}
