"""Reference model of the event-driven receive path's shared train engine (issue 33): the
US checker's outcomes computed from the edge front's presentations (hdl/edge_stamp.py)
alone, event by event, never cycle by cycle.

It is the specification the gateware engine is to meet, checked against the US checker
itself (tests/test_train_model.py): for every input without merged edges, the same
acceptances (cycle of ``train.accept``, arrival) and train ends (cycle of ``train.ended``,
pulse count, saturation) as :class:`hdl.us_checker.USChecker`, from the latched times. So
the event times below are the checker's, written as formulas of edge times:

* A *run* is a high stretch from rise ``r`` to fall ``f`` (its first low cycle). It becomes
  a *pulse* at ``p = r + mh - 1`` if it is still high then (``mh = max(1, min_high)``);
  until then it is *pending*.
* The *period* of a pulse is ``r - r_p``, ``r_p`` the rise of the channel's previous pulse
  (0, the reset cycle, before the first). A pulse *extends* the train if the train is
  active and the period lies in ``[period_min, period_max]``; otherwise it starts a new
  train (count 1, arrival ``r``), ending the old one if it was accepted:
  ``ended`` at ``p + 2``.
* The train is accepted at ``p + 2`` of the pulse that brings its count to
  ``max(1, pulses_required)``.
* *Silence*: from ``S = r_p + period_max + 2``, the first cycle ``T >= S`` whose previous
  cycle is not pending ends an active train (``ended`` at ``T + 1``, with the count and
  saturation so far). A run pending at ``S - 1`` defers it to the cycle after its fall.
* *Edges* (with ``edge_pulses``, the checker's ``_edges`` with every pair taken at once): a
  pulse that falls at ``F`` (its first low cycle) while its train is still active (before
  the silence: ``F < S`` of its own rise, ``F <= r + period_max + 1``) and is among the
  first ``centre_pulses`` pulses of that train (0 acts as 1, at most ``edge_pulses``) has
  its pair at ``F + 2`` (the cycle the checker offers it): its index in the train, the
  offsets ``r - arrival`` and ``F - arrival`` (what the edge store's read port gives: its
  stored fall is ``F + 1``, read less one), and the train's *centre word* through it,
  ``sum | count << 24``: the sum of the rising and falling offsets of its ``count = index
  + 1`` pairs (the edge store's centre word if the train's edges stopped there). A train
  that starts anew (a restart or after a silence) starts its pairs from index 0; a train
  never accepted has its pairs too (the checker offers them; the capture unit keeps those
  of the trains it registers).

* *Quiet* (the checker's ``train.quiet``, a level, whether a train is active or not): cycle
  ``t`` is quiet if ``t >= S`` (``S`` of the latest pulse whose pulse cycle is before ``t``,
  or of reset) and ``t - 1`` is not pending (nor a pulse's cycle). So a quiet stretch
  *starts* at ``S`` (unless ``S - 1`` is pending) or at the cycle after a pending run's
  fall (a glitch's, once ``S`` has passed), and *ends* at ``r + 1`` for a rise ``r`` in it;
  events ``("quiet_start", t)`` and ``("quiet_end", t)``, ``t`` the first cycle of the
  new level. (The capture unit arms a channel when it sees it quiet.)

(Exact while ``period_max >= min_high``; the checker's settings take two cycles after a
reset to apply, so the inputs start later.)
"""

__all__ = ["TrainEngineModel", "lift"]


def lift(low, width, now):
    """The full time of an edge presented at ``now`` with its low ``width`` bits: the
    latest time ``<= now`` with those bits (an edge is presented within ``2**width``
    cycles)."""
    return now - ((now - low) % (1 << width))


class _Channel:
    def __init__(self):
        self.level, self.run_r, self.pulsed = 0, 0, False
        self.r_p = 0                    # the previous pulse's rise (the reset cycle before any)
        self.active, self.accepted, self.count, self.saturated, self.arrival = False, False, 0, False, 0
        self.pairs, self.centre = 0, 0  # the train's pairs so far, and their sum
        self.quiet = False              # quiet in the cycle after `done`
        self.done = -1                  # the last cycle whose level is accounted for


class TrainEngineModel:
    """Feed it the presentations of :class:`hdl.edge_stamp.EdgeStamps` in order
    (:meth:`present`); it returns the events, ``("accept", cycle, arrival)``,
    ``("ended", cycle, pulses, saturated)``, with ``edge_pulses`` ``("edge", cycle,
    index, rise, fall, centre)``, and with ``quiet`` ``("quiet_start", cycle)`` and
    ``("quiet_end", cycle)`` per channel, at the US checker's cycles."""

    def __init__(self, channels, width, *, period_min, period_max, min_high, pulses_required, pulse_width=8,
                 edge_pulses=0, centre_pulses=None, quiet=False):
        self.width, self.quiet = width, quiet
        self.pmin, self.pmax = period_min, period_max
        self.mh, self.required = max(1, min_high), max(1, pulses_required)
        cp = edge_pulses if centre_pulses is None else centre_pulses
        self.centre_pulses = min(max(1, cp), edge_pulses)      # 0 if no edges
        self.top = (1 << pulse_width) - 1
        self.channels = [_Channel() for _ in range(channels)]
        self.events = [[] for _ in range(channels)]

    def present(self, cycle, f):
        """The presentation ``f`` (the fields, as :class:`EdgeStamps` gives them) seen in
        ``cycle``: it covers its channel's edges up to ``cycle - 2``."""
        k = f["channel"]
        ch = self.channels[k]
        end = cycle - 2
        edges = []
        rise = lift(f["rise"], self.width, cycle) if f["rose"] else None
        fall = lift(f["fall"], self.width, cycle) if f["fell"] else None
        if rise is not None and fall is not None:
            edges = [(fall, 0), (rise, 1)] if f["fall_first"] else [(rise, 1), (fall, 0)]
        elif rise is not None:
            edges = [(rise, 1)]
        elif fall is not None:
            edges = [(fall, 0)]
        for t, value in edges:
            if value == ch.level:       # merged away (its run lay inside the interval)
                continue
            self._segment(k, ch, t - 1)
            if not value and ch.pulsed and ch.active and ch.pairs < self.centre_pulses:
                # A pulse of the train fell at t (a silence at t or before ended the train).
                pair = (ch.run_r - ch.arrival, t - ch.arrival)
                ch.centre = (ch.centre if ch.pairs else 0) + sum(pair)
                ch.pairs += 1
                self.events[k].append(("edge", t + 2, ch.pairs - 1, *pair, ch.centre | ch.pairs << 24))
            ch.level = value
            if value:
                ch.run_r, ch.pulsed = t, False
        if f["merged"] and ch.level != f["high"]:
            # A merged run whose fall was lost: taken as one cycle long (a glitch).
            self._segment(k, ch, ch.run_r)
            ch.level = 0
        self._segment(k, ch, end)

    def _segment(self, k, ch, b):
        """Account for the cycles ``ch.done + 1 .. b``, whose level is ``ch.level``."""
        a = ch.done + 1
        if b < a:
            return
        if self.quiet:
            self._quiet(k, ch, a, b)
        while True:
            pulse = ch.run_r + self.mh - 1 if ch.level and not ch.pulsed else None
            silence = None
            if ch.active and not (ch.level and not ch.pulsed):
                # Silent at T if T >= S and T - 1 (in this stretch) is not pending.
                silence = max(ch.r_p + self.pmax + 2, a + 1)
                if silence > b + 1:
                    silence = None
            if silence is not None and (pulse is None or silence <= pulse):
                if ch.accepted:
                    self.events[k].append(("ended", silence + 1, ch.count, int(ch.saturated)))
                ch.active, ch.accepted, ch.count = False, False, 0
                continue
            if pulse is not None and pulse <= b:
                self._pulse(k, ch, pulse)
                continue
            break
        ch.done = b

    def _quiet(self, k, ch, a, b):
        """The quiet changes of cycles ``a + 1 .. b + 1`` (those ``a .. b`` decide)."""
        x0 = ch.r_p + self.pmax + 1                 # S - 1
        if ch.level and not ch.pulsed:
            # Pending (the pulse's own cycle too) from the run's rise until its pulse.
            p = ch.run_r + self.mh - 1
            if ch.quiet:                            # a is the rise
                self.events[k].append(("quiet_end", a + 1))
                ch.quiet = False
            if p > b:
                return
            a, x0 = p + 1, ch.run_r + self.pmax + 1
        u = max(a, x0)
        if not ch.quiet and u <= b:
            self.events[k].append(("quiet_start", u + 1))
            ch.quiet = True

    def _pulse(self, k, ch, p):
        period = ch.run_r - ch.r_p
        extends = ch.active and (self.pmin <= period <= self.pmax)
        if extends:
            before = ch.count
            if ch.count == self.top:
                ch.saturated = True
            else:
                ch.count += 1
            if not ch.accepted and before >= self.required - 1:
                ch.accepted = True
                self.events[k].append(("accept", p + 2, ch.arrival))
        else:
            if ch.active and ch.accepted:
                self.events[k].append(("ended", p + 2, ch.count, int(ch.saturated)))
            ch.active, ch.count, ch.saturated, ch.arrival, ch.pairs = True, 1, False, ch.run_r, 0
            ch.accepted = self.required == 1
            if ch.accepted:
                self.events[k].append(("accept", p + 2, ch.arrival))
        ch.r_p, ch.pulsed = ch.run_r, True
