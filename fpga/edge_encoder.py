"""The box's input stage in logic: per pixel clock, the threshold comparator and run encoder of
the paper ("Hardware": threshold, leading and trailing edge of each bright run), with the
grey sums and edge pixels firmware-core needs for grey centres and interpolated edges.

One pixel a clock. A run ends at its first dark pixel or at the line's last pixel; in that
clock the encoder presents one event (`run_event`), the fields of firmware-core's `EdgeEvent` with its
`EdgeGrey` (`crates/firmware-core/src/scan.rs`): what `EdgeEvent::to_run` turns into the run
`scan_line_u8` / `scan_line_u16` find in the same pixels. `EdgeFifo` puts the events in a
FIFO for the soft-core; an event that finds the FIFO full is dropped and counted, and
`overflow` stays set until the frame's `clear`, as the firmware flags a full run buffer.
"""

from amaranth import Module, Mux, Signal
from amaranth.lib import data, fifo, wiring
from amaranth.lib.wiring import In, Out


def event_layout(pixel_bits):
    """One run's event, firmware-core's `EdgeEvent` with its `EdgeGrey`. A run has at most
    65,535 pixels of at most 2¹⁶ − 1 above the threshold: `weight` < 2³², `weight_x` < 2⁴⁸."""
    return data.StructLayout(
        {
            "line": 16,
            "leading": 16,
            "trailing": 16,
            "weight": 32,
            "weight_x": 48,
            "before": pixel_bits,
            "before_valid": 1,
            "first": pixel_bits,
            "last": pixel_bits,
            "after": pixel_bits,
            "after_valid": 1,
            "saturated": 1,
        }
    )


def pixel_inputs(pixel_bits):
    """The ports a pixel stream drives, shared by `EdgeEncoder` and `EdgeFifo`."""
    return {
        "pixel": In(pixel_bits),
        "valid": In(1),
        "last": In(1),
        "line": In(16),
        "threshold": In(pixel_bits),
        "saturation": In(pixel_bits),
        "clear": In(1),
    }


class EdgeEncoder(wiring.Component):
    """Threshold comparator and run encoder, one pixel a clock.

    Inputs each clock: `pixel` with `valid`, `last` on a line's last pixel, `line` (the row
    number, held through the line), `threshold` and `saturation`. Output: `run_event` with
    `run_valid` for one clock when a run ends (not `event`: a Verilog keyword). A line is at most 65,535 pixels (firmware-core's
    limit); a longer one sets `too_long` (until `clear`) and its pixels past the limit are
    ignored.
    """

    def __init__(self, pixel_bits=8):
        self.pixel_bits = pixel_bits
        super().__init__(
            {
                **pixel_inputs(pixel_bits),
                "run_event": Out(event_layout(pixel_bits)),
                "run_valid": Out(1),
                "too_long": Out(1),
            }
        )

    def elaborate(self, platform):
        m = Module()
        bits = self.pixel_bits
        x = Signal(16)  # position of the pixel now at the input
        x_full = Signal()  # the line passed 65,535 pixels: the rest of it is ignored
        in_run = Signal()
        start = Signal(16)
        weight = Signal(32)
        weight_x = Signal(48)
        first = Signal(bits)
        last_px = Signal(bits)
        before = Signal(bits)
        before_valid = Signal()
        saturated = Signal()
        previous = Signal(bits)  # the pixel before the one at the input

        over = self.valid & (x_full | (x == 0xFFFF))
        take = self.valid & ~over
        bright = self.pixel >= self.threshold
        w = Signal(bits)
        wx = Signal(48)
        m.d.comb += [w.eq(self.pixel - self.threshold), wx.eq(w * x)]
        sat_now = self.pixel >= self.saturation

        # The run's sums with this pixel, for an event in this same clock.
        weight_next = Signal(32)
        weight_x_next = Signal(48)
        saturated_next = Signal()
        m.d.comb += [
            weight_next.eq(Mux(in_run, weight + w, w)),
            weight_x_next.eq(Mux(in_run, weight_x + wx, wx)),
            saturated_next.eq(Mux(in_run, saturated | sat_now, sat_now)),
        ]

        def emit(**fields):
            m.d.sync += [self.run_valid.eq(1), self.run_event.line.eq(self.line)]
            m.d.sync += [getattr(self.run_event, name).eq(value) for name, value in fields.items()]

        def emit_open_run(trailing, after, after_valid):
            """The run held in the registers, ending before the pixel at the input."""
            emit(
                leading=start,
                trailing=trailing,
                weight=weight,
                weight_x=weight_x,
                before=before,
                before_valid=before_valid,
                first=first,
                last=last_px,
                after=after,
                after_valid=after_valid,
                saturated=saturated,
            )

        m.d.sync += self.run_valid.eq(0)
        with m.If(self.clear):
            m.d.sync += self.too_long.eq(0)
        with m.If(take):
            m.d.sync += [previous.eq(self.pixel), x.eq(Mux(self.last, 0, x + 1))]
            with m.If(bright):
                with m.If(~in_run):
                    m.d.sync += [start.eq(x), first.eq(self.pixel), before.eq(previous), before_valid.eq(x != 0)]
                m.d.sync += [
                    weight.eq(weight_next),
                    weight_x.eq(weight_x_next),
                    saturated.eq(saturated_next),
                    last_px.eq(self.pixel),
                    in_run.eq(~self.last),
                ]
                with m.If(self.last):
                    # The run ends with the line: its last pixel is this one, nothing after it.
                    emit(
                        leading=Mux(in_run, start, x),
                        trailing=x + 1,
                        weight=weight_next,
                        weight_x=weight_x_next,
                        before=Mux(in_run, before, previous),
                        before_valid=Mux(in_run, before_valid, x != 0),
                        first=Mux(in_run, first, self.pixel),
                        last=self.pixel,
                        after=0,
                        after_valid=0,
                        saturated=saturated_next,
                    )
            with m.Elif(in_run):
                # The first dark pixel after a run: the run ends before it.
                m.d.sync += in_run.eq(0)
                emit_open_run(x, self.pixel, 1)
        with m.If(over):
            # Pixel 65,535 and on: ignored, as firmware-core's scanner cuts the line there; a
            # run still open ends at the cut with nothing after it.
            m.d.sync += [self.too_long.eq(1), x_full.eq(~self.last), in_run.eq(0)]
            with m.If(self.last):
                m.d.sync += x.eq(0)
            with m.If(in_run):
                emit_open_run(0xFFFF, 0, 0)
        return m


class EdgeFifo(wiring.Component):
    """`EdgeEncoder` writing a FIFO of events for a processor to read (`r_data`, `r_en`,
    `r_rdy`, as `amaranth.lib.fifo.SyncFIFO`). `overflow` is set when an event found the FIFO
    full (the event is lost) and `dropped` counts them, until `clear`."""

    def __init__(self, pixel_bits=8, depth=32):
        self.pixel_bits = pixel_bits
        self.depth = depth
        layout = event_layout(pixel_bits)
        super().__init__(
            {
                **pixel_inputs(pixel_bits),
                "r_data": Out(layout),
                "r_en": In(1),
                "r_rdy": Out(1),
                "overflow": Out(1),
                "dropped": Out(16),
                "too_long": Out(1),
            }
        )

    def elaborate(self, platform):
        m = Module()
        m.submodules.encoder = encoder = EdgeEncoder(self.pixel_bits)
        width = event_layout(self.pixel_bits).size
        m.submodules.queue = queue = fifo.SyncFIFO(width=width, depth=self.depth)
        m.d.comb += [getattr(encoder, name).eq(getattr(self, name)) for name in pixel_inputs(self.pixel_bits)]
        m.d.comb += [
            self.too_long.eq(encoder.too_long),
            queue.w_data.eq(encoder.run_event.as_value()),
            queue.w_en.eq(encoder.run_valid),
            self.r_data.eq(queue.r_data),
            self.r_rdy.eq(queue.r_rdy),
            queue.r_en.eq(self.r_en),
        ]
        with m.If(self.clear):
            m.d.sync += [self.overflow.eq(0), self.dropped.eq(0)]
        with m.Elif(encoder.run_valid & ~queue.w_rdy):
            m.d.sync += [self.overflow.eq(1), self.dropped.eq(self.dropped + (self.dropped != 0xFFFF))]
        return m


__all__ = ["EdgeEncoder", "EdgeFifo", "event_layout"]
