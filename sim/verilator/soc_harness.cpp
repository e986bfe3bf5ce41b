// C interface to the Verilated SoC (soc/soc.py: a RISC-V core running the C firmware
// beside the peripheral), loaded from Python with ctypes (sim/verilator/__init__.py).
// Comparator events as in harness.cpp (events.h: applied before the rising edge of their
// cycle); the UART's 8N1 line is decoded here into bytes, sampled in the middle of each bit.
#include <cstdint>
#include <string>
#include "Vsoc.h"
#include "verilated.h"
#include "events.h"

struct Sim {
    VerilatedContext ctx;
    Vsoc *top;
    uint64_t cycle = 0;
    Events events;
    uint32_t divisor = 0;             // cycles per UART bit
    // UART decoder: 0 idle; else counting down to the next sample of bit `bit`.
    uint32_t countdown = 0;
    int bit = -1;
    uint32_t shift = 0;
    std::string out;                  // bytes received and not yet taken
    uint64_t framing_errors = 0;
};

static void tick(Sim *s) {
    s->events.apply(s->top, s->cycle);
    s->top->clk = 0;
    s->top->eval();
    s->top->clk = 1;
    s->top->eval();
    s->cycle++;
    int line = s->top->tx;
    if (s->bit < 0) {
        if (!line) {                      // start bit: sample it in its middle
            s->bit = 0;
            s->countdown = s->divisor / 2;
        }
    } else if (--s->countdown == 0) {
        if (s->bit == 0) {
            if (line) s->bit = -1;        // a glitch, not a start bit
            else { s->bit = 1; s->shift = 0; s->countdown = s->divisor; }
        } else if (s->bit <= 8) {
            s->shift |= (uint32_t)line << (s->bit - 1);
            s->bit++;
            s->countdown = s->divisor;
        } else {                          // the stop bit
            if (line) s->out.push_back((char)s->shift);
            else s->framing_errors++;
            s->bit = -1;
        }
    }
}

extern "C" {

void *sim_new(unsigned channels, uint32_t divisor) {
    Sim *s = new Sim();
    s->top = new Vsoc(&s->ctx);
    s->events.channels = channels;
    s->divisor = divisor;
    s->top->clk = 0;
    s->top->rx = 0;
    s->top->trigger = 0;
    s->top->rst = 1;                      // a reset cycle: the cores need one
    s->top->eval();
    tick(s);
    s->top->rst = 0;
    s->cycle = 0;                         // cycle 0 is the first out of reset, as in harness.cpp
    return s;
}

void sim_free(void *p) {
    Sim *s = static_cast<Sim *>(p);
    s->top->final();
    delete s->top;
    delete s;
}

void sim_load(void *p, const uint64_t *cycles, const uint32_t *levels, uint64_t n) {
    static_cast<Sim *>(p)->events.load(cycles, levels, n);
}

uint64_t sim_cycle(void *p) { return static_cast<Sim *>(p)->cycle; }

uint64_t sim_framing_errors(void *p) { return static_cast<Sim *>(p)->framing_errors; }

int sim_leds(void *p) { return static_cast<Sim *>(p)->top->leds; }

// Run until `limit` cycles have passed in all, or until a line ends on the UART if
// stop_on_line. Returns the bytes received and not yet taken.
uint64_t sim_run(void *p, uint64_t limit, int stop_on_line) {
    Sim *s = static_cast<Sim *>(p);
    while (s->cycle < limit) {
        tick(s);
        if (stop_on_line && !s->out.empty() && s->out.back() == '\n') break;
    }
    return s->out.size();
}

// Take up to `max` bytes received; returns how many.
uint64_t sim_uart(void *p, char *buf, uint64_t max) {
    Sim *s = static_cast<Sim *>(p);
    uint64_t n = s->out.size() < max ? s->out.size() : max;
    s->out.copy(buf, n);
    s->out.erase(0, n);
    return n;
}

}
