// The comparator events of both harnesses (harness.cpp, soc_harness.cpp): loaded from
// Python as two arrays, applied to the model's rx and trigger inputs between clock
// cycles (an event scheduled for cycle n before the rising edge of cycle n, as the
// Amaranth backend applies it).
#pragma once
#include <cstdint>
#include <vector>

struct Events {
    std::vector<uint64_t> cycle;
    std::vector<uint32_t> level;      // rx bits, trigger in bit `channels`
    size_t next = 0;
    unsigned channels = 0;

    void load(const uint64_t *cycles, const uint32_t *levels, uint64_t n) {
        cycle.assign(cycles, cycles + n);
        level.assign(levels, levels + n);
        next = 0;
    }

    // Apply every event due by cycle `now`; whether there was one.
    template <class Top> bool apply(Top *top, uint64_t now) {
        bool any = false;
        while (next < cycle.size() && cycle[next] <= now) {
            uint32_t l = level[next++];
            top->rx = l & ((1u << channels) - 1);
            top->trigger = (l >> channels) & 1;
            any = true;
        }
        return any;
    }

    // The cycle of the next event, or `limit` if there is none before it.
    uint64_t next_before(uint64_t limit) const {
        return next < cycle.size() && cycle[next] < limit ? cycle[next] : limit;
    }
};
