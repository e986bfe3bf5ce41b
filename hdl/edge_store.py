"""The capture unit's edge store: the pairs of edges the checkers time, in a block RAM,
their sums per channel, and the read port the record ring copies them from."""

import operator
from functools import reduce

from amaranth import Array, Cat, Module, Mux, Signal
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out


__all__ = ["EdgeStore", "edge_block"]


def edge_block(edge_pulses):
    """Words a channel's pairs take in the edge store and in a record: ``edge_pulses``
    rounded up to a power of two."""
    return 1 << (edge_pulses - 1).bit_length()


class EdgeStore(wiring.Component):
    """The pairs of edges the checkers time, in a block RAM, and their sums.

    Word ``k * edge_block + i`` holds pulse i of channel k, ``rise | fall << 16`` (as
    the checker gives them, the fall's a cycle late; read as offsets from the channel's
    arrival); word
    ``channels * edge_block + k`` is channel k's *centre word*, ``sum | count << 24``:
    the sum of the rising and falling edges of its first ``count`` pulses.

    While ``run`` it takes one waiting pair a cycle, from the channels in turn (each
    channel's turn comes every ``channels`` cycles); with ``direct``, the one pair the
    caller puts (``put``, ``put_channel``, ``put_index``, ``put_rise``, ``put_fall``; taken,
    ``put_taken``, while ``run``) instead. While ``sum`` it reads every pair once
    and writes each channel's centre word from its first ``count[k]`` pairs; ``summed`` is
    high from the cycle after the last is written until ``sum`` falls. The read port (two
    cycles of latency, when not summing) gives the word at ``read_addr``, a pair as
    offsets from its channel's arrival; a pulse at or beyond its channel's ``count``
    reads 0 (its word may hold an older train's).

    Members
    -------
    run, sum : In(1)
    edge : In(channels)
    index : In(range(edge_pulses)).array(channels)
    rise, fall : In(EDGE_WIDTH).array(channels)
    taken : Out(channels)
    count : In(range(edge_pulses + 1)).array(channels)
    arrival : In(EDGE_WIDTH).array(channels)
        The low bits of each channel's arrival: a pair's offsets are its timestamps minus it.
        (With ``arrival_port``: read through ``base_addr``, a channel, and ``base_data``, its
        arrival's low bits in the same cycle, instead.)
    summed : Out(1)
    read_addr : In(range((edge_block + 1) * channels))
    read_data : Out(32)

    Attributes
    ----------
    ram : Memory
    """

    def __init__(self, *, channels, edge_pulses, edge_width, arrival_port=False, direct=False):
        self.channels, self.edge_pulses, self.edge_width = channels, edge_pulses, edge_width
        self.arrival_port, self.direct = arrival_port, direct
        if direct:
            taking = {"put": In(1), "put_channel": In(range(channels)), "put_index": In(range(edge_pulses)),
                      "put_rise": In(edge_width), "put_fall": In(edge_width), "put_taken": Out(1)}
        else:
            taking = {"edge": In(channels), "index": In(range(edge_pulses)).array(channels),
                      "rise": In(edge_width).array(channels), "fall": In(edge_width).array(channels),
                      "taken": Out(channels)}
        arrivals = ({"base_addr": Out(range(channels)), "base_data": In(edge_width)} if arrival_port
                    else {"arrival": In(edge_width).array(channels)})
        self.block = edge_block(edge_pulses)
        self.centres = channels * self.block      # the first centre word
        self.size = self.centres + channels
        super().__init__({
            "run":        In(1),
            "sum":        In(1),
            **taking,
            "count":      In(range(edge_pulses + 1)).array(channels),
            **arrivals,
            "summed":     Out(1),
            "read_addr":  In(range(self.size)),
            "read_data":  Out(32),
        })
        self.ram = Memory(shape=32, depth=self.size, init=[])

    def elaborate(self, platform):
        m = Module()
        n, ew, block = self.channels, self.edge_width, self.block
        bits = (block - 1).bit_length()
        m.submodules.ram = ram = self.ram
        wr, rd = ram.write_port(), ram.read_port()

        channel, index = Signal(range(n)), Signal(range(self.edge_pulses))
        if self.direct:
            # One pair a cycle from the caller, taken while running.
            taking = self.put & self.run
            m.d.comb += [self.put_taken.eq(taking), channel.eq(self.put_channel), index.eq(self.put_index)]
            pair_data = Cat(self.put_rise, self.put_fall)
        else:
            # Taking: at most one channel a cycle, its fields the OR of the masked ones.
            turn = Signal(n, init=1)        # one-hot
            m.d.sync += turn.eq(turn.rotate_left(1))
            taken = self.taken
            m.d.comb += taken.eq(self.edge & turn & self.run.replicate(n))

            def chosen(values):
                return reduce(operator.or_, [Mux(taken[k], values[k], 0) for k in range(n)])
            m.d.comb += [channel.eq(chosen(list(range(n)))), index.eq(chosen(self.index))]
            taking = taken.any()
            pair_data = Cat(chosen(self.rise)[:ew], chosen(self.fall)[:ew])
        pair_addr = Signal(range(self.size))
        m.d.comb += pair_addr.eq(Cat(index[:bits], channel) if bits else channel)

        # Reading, for the sums or through the read port, in two cycles: the RAM, then the
        # offsets (a pair's timestamps minus its channel's arrival; 0 for a pulse at or
        # beyond its channel's count) into `data`. The counts and arrivals are steady
        # while anything is read: the counts are registered.
        step = Signal(range(n * block + 1))     # the sum's next pair
        addr = Signal(range(self.size))
        m.d.comb += [addr.eq(Mux(self.sum, step, self.read_addr)), rd.addr.eq(addr)]
        count_q = Array(Signal(range(self.edge_pulses + 1), name=f"count_q{k}") for k in range(n))
        m.d.sync += [count_q[k].eq(self.count[k]) for k in range(n)]
        # Whether the word read is kept, for each address source apart (from flip-flops:
        # the address multiplexer is not before the compare), chosen a cycle later.
        def kept(address):
            return (address >= self.centres) | ((address[:bits] if bits else 0) < count_q[address[bits:]])
        keep_step, keep_read, summing = Signal(), Signal(), Signal()
        is_pair, base = Signal(), Signal(ew)      # base: the arrival of the word's channel
        m.d.sync += [keep_step.eq(kept(step)), keep_read.eq(kept(self.read_addr)), summing.eq(self.sum),
                     is_pair.eq(addr < self.centres)]
        if self.arrival_port:
            m.d.comb += self.base_addr.eq(addr[bits:])
            m.d.sync += base.eq(self.base_data)
        else:
            m.d.sync += base.eq(Array(self.arrival)[addr[bits:]])
        keep = Mux(summing, keep_step, keep_read)
        data = self.read_data
        with m.If(~keep):
            m.d.sync += data.eq(0)
        with m.Elif(is_pair):
            # (A stored fall is the cycle after the fall's: fall + ~base = fall - base - 1.)
            m.d.sync += data.eq(Cat((rd.data[:ew] - base)[:ew], (rd.data[ew:2 * ew] + ~base)[:ew]))
        with m.Else():
            m.d.sync += data.eq(rd.data)

        # The sums: pair `step` read in one cycle, its offsets ready two cycles later,
        # added up in the next two (the pair's own sum registered first, for timing); after
        # a channel's last pair its centre word is written, a cycle later.
        def later(*signals):
            out = [Signal.like(x, name=f"{x.name}_q") for x in signals]
            m.d.sync += [o.eq(x) for o, x in zip(out, signals)]
            return out
        read_ch, read_first, read_last, read_valid = Signal(range(n)), Signal(), Signal(), Signal()
        with m.If(self.sum):
            with m.If(step != n * block):
                m.d.sync += step.eq(step + 1)
            m.d.sync += [read_valid.eq(step != n * block), read_ch.eq(step[bits:]),
                         read_first.eq(step[:bits] == 0 if bits else 1),
                         read_last.eq(step[:bits] == block - 1 if bits else 1)]
        with m.Else():
            m.d.sync += [step.eq(0), read_valid.eq(0)]
        data_ch, data_first, data_last, data_valid = later(read_ch, read_first, read_last, read_valid)
        pair, pair_ch, pair_first, pair_last, pair_valid = Signal(ew + 1), *later(data_ch, data_first, data_last,
                                                                                   data_valid)
        m.d.sync += pair.eq(data[:ew] + data[ew:2 * ew])
        total, total_ch, total_ready = Signal(24), Signal(range(n)), Signal()
        m.d.sync += [total_ready.eq(pair_valid & pair_last & self.sum), total_ch.eq(pair_ch)]
        with m.If(pair_valid):
            m.d.sync += total.eq(Mux(pair_first, 0, total) + pair)
        m.d.sync += self.summed.eq(self.sum & (step == n * block)
                                   & ~(read_valid | data_valid | pair_valid | total_ready))

        m.d.comb += [wr.en.eq(taking | total_ready),
                     wr.addr.eq(Mux(total_ready, self.centres + total_ch, pair_addr)),
                     wr.data.eq(Mux(total_ready, Cat(total, count_q[total_ch]), pair_data))]
        return m
