//! PRIMAS box firmware for QEMU: one camera, one rendered frame from flash. With the
//! `softcore` feature the RV32 build is the same for an FPGA soft-core's RTL
//! (`scripts/softcore`, PicoRV32), its counts then the core's cycles; `vexriscv` also moves
//! RAM and devices to that core's LiteX layout.
//!
//! Output on the UART: a stream-description packet, the frame's camera packet, and the
//! packets of the frame's runs sent as edge events with grey values and without (a plain
//! comparator) — the exact bytes the host build produces — then the text line
//! `ICOUNT frame=N dark=N edge=N edge_binary=N events=N pixels=N bars=N,N,N,N` with
//! instruction counts of the frame, an all-dark frame, the two frames of edge events (each
//! to its packet), and comparator events of 30 × 4, 30 × 20, 10 × 4 and 10 × 20 bars
//! (markers × lines, one run per line each), which split the cost per run, per line and per
//! marker.
#![no_std]
#![no_main]
// The co-simulation sends only what the encoder delivers: the rest of the frame path rests.
#![cfg_attr(feature = "cosim", allow(dead_code, unused_imports))]

use primas_firmware_core::blob::ring_weight_floor;
use primas_firmware_core::wire::{StreamDescription, encode_description};
use primas_firmware_core::{CameraPipeline, CentreMethod, Config, EdgeEvent, FrameProcessor, MarkerList, Run, RunSink};

const WIDTH: u16 = 604;
const HEIGHT: u16 = 288;
const THRESHOLD: u16 = 60;
static FRAME: &[u8; WIDTH as usize * HEIGHT as usize] =
    include_bytes!("../../../fixtures/frames/primas-604x288-30.gray");

/// Collects one line's runs as the edge events a front end with grey values would send.
struct EventRecorder<'a> {
    events: &'a mut [EdgeEvent],
    len: usize,
    line: u16,
    pixels: &'a [u8],
}

impl RunSink for EventRecorder<'_> {
    fn push_run(&mut self, run: Run) -> bool {
        let Some(slot) = self.events.get_mut(self.len) else {
            return false;
        };
        *slot = EdgeEvent::with_grey(self.line, &run, self.pixels);
        self.len += 1;
        true
    }
}

/// The sim's frame: background 10, noise 2 grey levels.
fn config() -> Config {
    Config { weight_floor: ring_weight_floor(10, 2, THRESHOLD), ..Config::new(WIDTH, HEIGHT, THRESHOLD) }
}

/// Sends the stream description of the one camera (its ring centre) and returns that camera's
/// pipeline.
fn send_description(write: &mut impl FnMut(u8), buf: &mut [u8]) -> CameraPipeline<128, 64, 64> {
    let pipeline = CameraPipeline::<128, 64, 64>::new(0, config(), CentreMethod::Ring);
    let mut description = StreamDescription { rate_millihz: 100_000, camera_count: 1, ..StreamDescription::default() };
    description.cameras[0] = pipeline.description();
    if let Ok(n) = encode_description(&description, buf) {
        buf.iter().take(n).for_each(|&b| write(b));
    }
    pipeline
}

/// One frame of edge events through a pipeline to its packet, sent when `send`; the count
/// it took.
fn events_to_packet(
    events: &[EdgeEvent],
    method: CentreMethod,
    send: bool,
    write: &mut impl FnMut(u8),
    count: &impl Fn() -> u64,
    buf: &mut [u8],
) -> u64 {
    let mut pipeline = CameraPipeline::<128, 64, 64>::new(0, config(), method);
    let t0 = count();
    let packet = pipeline.process_edges(events, 0, buf);
    let n = count() - t0;
    if let Ok(len) = packet
        && send
    {
        buf.iter().take(len).for_each(|&b| write(b));
    }
    n
}

/// The firmware proper, independent of the target: `write` sends one byte, `count` reads an
/// instruction counter.
#[cfg(not(feature = "cosim"))]
fn run(write: &mut impl FnMut(u8), count: &impl Fn() -> u64) {
    let mut buf = [0u8; 1024];
    let config = config();
    let mut pipeline = send_description(write, &mut buf);

    let t0 = count();
    let packet = pipeline.process_u8(FRAME, 0, &mut buf);
    let frame_count = count() - t0;
    if let Ok(n) = packet {
        buf.iter().take(n).for_each(|&b| write(b));
    }

    // An all-dark frame of the same size, through the same calls as the pipeline's.
    let dark_line = [0u8; WIDTH as usize];
    let mut processor = FrameProcessor::<128, 64>::new(config);
    let mut markers = MarkerList::<64>::default();
    let t0 = count();
    for y in 0..HEIGHT {
        let above: &[u8] = if y == 0 { &[] } else { &dark_line };
        processor.push_line_u8_after(&dark_line, above, &mut markers);
    }
    processor.finish_frame(&mut markers);
    let dark_count = count() - t0;

    // The frame's runs, delivered as edge events, each frame of events through a pipeline
    // to its wire packet: with grey values (the edge-interpolated centre is sent), and from
    // a plain comparator (eq. 1's centre).
    let mut events = [EdgeEvent { line: 0, leading: 0, trailing: 1, grey: None }; 512];
    let mut n_events = 0;
    for (y, line) in FRAME.chunks(usize::from(WIDTH)).enumerate() {
        let mut recorder = EventRecorder {
            events: events.get_mut(n_events..).unwrap_or(&mut []),
            len: 0,
            line: y as u16,
            pixels: line,
        };
        primas_firmware_core::scan::scan_line_u8(line, THRESHOLD as u8, 255, &mut recorder);
        n_events += recorder.len;
    }
    let events = events.get_mut(..n_events).unwrap_or(&mut []);
    let edge_count = events_to_packet(events, CentreMethod::Edge, true, write, count, &mut buf);
    for e in events.iter_mut() {
        e.grey = None;
    }
    let binary_count = events_to_packet(events, CentreMethod::Binary, true, write, count, &mut buf);

    // Comparator events of m separate bars, 5 px wide and l lines tall, side by side: the
    // four counts give the cost per run, per line and per marker apart (not sent).
    let mut bars = [EdgeEvent { line: 0, leading: 0, trailing: 1, grey: None }; 30 * 20];
    let mut bar_counts = [0u64; 4];
    for (slot, (m, l)) in bar_counts.iter_mut().zip([(30u16, 4u16), (30, 20), (10, 4), (10, 20)]) {
        let mut n = 0;
        for y in 0..l {
            for k in 0..m {
                if let Some(e) = bars.get_mut(n) {
                    *e = EdgeEvent { line: 100 + y, leading: 10 + 20 * k, trailing: 15 + 20 * k, grey: None };
                    n += 1;
                }
            }
        }
        *slot = events_to_packet(bars.get(..n).unwrap_or(&[]), CentreMethod::Binary, false, write, count, &mut buf);
    }

    let mut text = TextWriter { write };
    text.str("\nICOUNT frame=");
    text.num(frame_count);
    text.str(" dark=");
    text.num(dark_count);
    text.str(" edge=");
    text.num(edge_count);
    text.str(" edge_binary=");
    text.num(binary_count);
    text.str(" events=");
    text.num(n_events as u64);
    text.str(" pixels=");
    text.num(u64::from(WIDTH) * u64::from(HEIGHT));
    text.str(" bars=");
    for (i, &c) in bar_counts.iter().enumerate() {
        if i > 0 {
            text.str(",");
        }
        text.num(c);
    }
    text.str("\n");
}

/// The box with its edge encoder in logic (`scripts/softcore`'s co-simulation): after the
/// stream description, `start` lets the camera's lines flow into the encoder; the frame's
/// runs arrive from its FIFO (`next_event`, `None` once the frame is over) and go to their
/// packets as `run` sends the events it makes itself. Then the text line
/// `COSIM events=N dropped=N lost=N wait=N edge=N edge_binary=N`: events taken, events the
/// FIFO dropped (`dropped`), events beyond this firmware's 512, and the counts of the
/// frame's arrival and of its two packets.
#[cfg(feature = "cosim")]
fn run_events(
    write: &mut impl FnMut(u8),
    count: &impl Fn() -> u64,
    start: &mut impl FnMut(),
    next_event: &mut impl FnMut() -> Option<EdgeEvent>,
    dropped: &impl Fn() -> u32,
) {
    let mut buf = [0u8; 1024];
    send_description(write, &mut buf);
    let mut events = [EdgeEvent { line: 0, leading: 0, trailing: 1, grey: None }; 512];
    let (mut n, mut lost) = (0usize, 0u64);
    start();
    let t0 = count();
    while let Some(event) = next_event() {
        match events.get_mut(n) {
            Some(slot) => {
                *slot = event;
                n += 1;
            }
            None => lost += 1,
        }
    }
    let wait = count() - t0;
    let events = events.get_mut(..n).unwrap_or(&mut []);
    let edge = events_to_packet(events, CentreMethod::Edge, true, write, count, &mut buf);
    for e in events.iter_mut() {
        e.grey = None;
    }
    let binary = events_to_packet(events, CentreMethod::Binary, true, write, count, &mut buf);
    let mut text = TextWriter { write };
    for (name, value) in [
        ("\nCOSIM events=", n as u64),
        (" dropped=", u64::from(dropped())),
        (" lost=", lost),
        (" wait=", wait),
        (" edge=", edge),
        (" edge_binary=", binary),
    ] {
        text.str(name);
        text.num(value);
    }
    text.str("\n");
}

struct TextWriter<'a, W: FnMut(u8)> {
    write: &'a mut W,
}

impl<W: FnMut(u8)> TextWriter<'_, W> {
    fn str(&mut self, s: &str) {
        s.bytes().for_each(|b| (self.write)(b));
    }

    fn num(&mut self, mut v: u64) {
        let mut digits = [0u8; 20];
        let mut n = 0;
        loop {
            if let Some(d) = digits.get_mut(n) {
                *d = b'0' + (v % 10) as u8;
            }
            n += 1;
            v /= 10;
            if v == 0 || n == digits.len() {
                break;
            }
        }
        digits.iter().take(n).rev().for_each(|&d| (self.write)(d));
    }
}

#[cfg(target_arch = "arm")]
mod target {
    use cortex_m::peripheral::syst::SystClkSource;
    use cortex_m_rt::entry;

    /// CMSDK APB UART0 of the MPS2 boards.
    const UART0: usize = 0x4000_4000;
    /// SysTick runs at the 25 MHz system clock; under `-icount shift=0` QEMU executes one
    /// instruction per nanosecond, so one tick is 40 instructions.
    const INSTRUCTIONS_PER_TICK: u64 = 40;

    fn uart_write(b: u8) {
        // SAFETY: MMIO registers of the UART on this machine.
        unsafe {
            let state = (UART0 + 0x4) as *const u32;
            while core::ptr::read_volatile(state) & 1 != 0 {}
            core::ptr::write_volatile(UART0 as *mut u32, u32::from(b));
        }
    }

    /// Instructions so far, to a tick. Out of line so that benchmarks/qemu-profile.py finds
    /// every reading at its entry.
    #[inline(never)]
    fn instructions() -> u64 {
        // SysTick counts down from 2²⁴ − 1; the complement counts up (wraps after 671 M
        // instructions, far more than one phase takes).
        u64::from(0x00ff_ffff - cortex_m::peripheral::SYST::get_current()) * INSTRUCTIONS_PER_TICK
    }

    #[entry]
    fn main() -> ! {
        // Taken once, at reset: never `None` here, and no panic path for it either.
        let Some(mut p) = cortex_m::Peripherals::take() else {
            cortex_m_semihosting::debug::exit(cortex_m_semihosting::debug::EXIT_FAILURE);
            loop {
                core::hint::spin_loop();
            }
        };
        // SAFETY: enable the UART transmitter (CTRL bit 0) and set a legal baud divider.
        unsafe {
            core::ptr::write_volatile((UART0 + 0x10) as *mut u32, 16);
            core::ptr::write_volatile((UART0 + 0x8) as *mut u32, 1);
        }
        p.SYST.set_clock_source(SystClkSource::Core);
        p.SYST.set_reload(0x00ff_ffff);
        p.SYST.clear_current();
        p.SYST.enable_counter();
        super::run(&mut uart_write, &instructions);
        cortex_m_semihosting::debug::exit(cortex_m_semihosting::debug::EXIT_SUCCESS);
        loop {
            core::hint::spin_loop();
        }
    }

    #[panic_handler]
    fn panic(_: &core::panic::PanicInfo) -> ! {
        cortex_m_semihosting::debug::exit(cortex_m_semihosting::debug::EXIT_FAILURE);
        loop {
            core::hint::spin_loop();
        }
    }
}

#[cfg(target_arch = "riscv32")]
mod target {
    core::arch::global_asm!(
        ".section .text.start",
        ".global _start",
        "_start:",
        "  la sp, _stack_top",
        "  la t0, __bss_start",
        "  la t1, __bss_end",
        "1: bgeu t0, t1, 2f",
        "  sw zero, 0(t0)",
        "  addi t0, t0, 4",
        "  j 1b",
        "2: call primas_main",
        "3: j 3b",
    );

    /// The 16550 UART of QEMU's virt machine.
    #[cfg(not(feature = "vexriscv"))]
    const UART: usize = 0x1000_0000;
    /// QEMU's sifive_test device: writing 0x5555 ends the simulation successfully.
    #[cfg(not(feature = "vexriscv"))]
    const TEST_DEVICE: usize = 0x0010_0000;
    /// The same two devices on the VexRiscv board, in the I/O region (bit 31 set: not cached).
    #[cfg(feature = "vexriscv")]
    const UART: usize = 0xF000_0000;
    /// See the other `TEST_DEVICE`.
    #[cfg(feature = "vexriscv")]
    const TEST_DEVICE: usize = 0xF010_0000;

    fn uart_write(b: u8) {
        // SAFETY: MMIO registers of the UART on this machine.
        unsafe {
            while core::ptr::read_volatile((UART + 5) as *const u8) & 0x20 == 0 {}
            core::ptr::write_volatile(UART as *mut u8, b);
        }
    }

    #[cfg(not(any(feature = "softcore", feature = "vexriscv")))]
    fn instret() -> u64 {
        let (lo, hi): (u32, u32);
        // SAFETY: reading the instruction-retired counter CSRs has no side effects.
        unsafe {
            core::arch::asm!("csrr {0}, minstret", "csrr {1}, minstreth", out(reg) lo, out(reg) hi);
        }
        u64::from(lo) | (u64::from(hi) << 32)
    }

    /// On a soft-core the count is the core's own cycle counter (the user-level `cycle` CSR;
    /// PicoRV32 has no machine-mode counters): cycles, not instructions.
    #[cfg(any(feature = "softcore", feature = "vexriscv"))]
    fn instret() -> u64 {
        let (lo, hi): (u32, u32);
        // SAFETY: reading the cycle counter CSRs has no side effects.
        unsafe {
            core::arch::asm!("csrr {0}, cycle", "csrr {1}, cycleh", out(reg) lo, out(reg) hi);
        }
        u64::from(lo) | (u64::from(hi) << 32)
    }

    fn exit(code: u32) -> ! {
        // SAFETY: the test device is MMIO on this machine.
        unsafe { core::ptr::write_volatile(TEST_DEVICE as *mut u32, code) };
        loop {
            core::hint::spin_loop();
        }
    }

    #[cfg(not(feature = "cosim"))]
    #[unsafe(no_mangle)]
    extern "C" fn primas_main() -> ! {
        super::run(&mut uart_write, &instret);
        exit(0x5555)
    }

    /// The edge encoder's FIFO as the co-simulation maps it (fpga/softcore/cosim_tb.cpp):
    /// +0 status (bit 0 an event waiting, bit 1 the frame over, bits 16–31 events dropped),
    /// +4 … +28 the waiting event in seven words (line | leading << 16; trailing | flags << 16,
    /// the flags before-valid, after-valid, saturated; weight; weight_x low, high;
    /// before | first << 16; last | after << 16: reading the last takes the event), +32 start
    /// (write: the camera's lines begin).
    #[cfg(feature = "cosim")]
    const FIFO: usize = 0x2000_0000;

    #[cfg(feature = "cosim")]
    fn fifo(offset: usize) -> u32 {
        // SAFETY: MMIO registers of the co-simulated FIFO.
        unsafe { core::ptr::read_volatile((FIFO + offset) as *const u32) }
    }

    #[cfg(feature = "cosim")]
    fn next_event() -> Option<primas_firmware_core::EdgeEvent> {
        use primas_firmware_core::{EdgeEvent, EdgeGrey};
        loop {
            let status = fifo(0);
            if status & 1 != 0 {
                let words = [fifo(4), fifo(8), fifo(12), fifo(16), fifo(20), fifo(24), fifo(28)];
                let [w0, w1, weight, x_low, x_high, w5, w6] = words;
                let low = |w: u32| (w & 0xffff) as u16;
                let high = |w: u32| (w >> 16) as u16;
                let flags = high(w1);
                return Some(EdgeEvent {
                    line: low(w0),
                    leading: high(w0),
                    trailing: low(w1),
                    grey: Some(EdgeGrey {
                        weight,
                        weight_x: u64::from(x_low) | (u64::from(x_high) << 32),
                        before: (flags & 1 != 0).then_some(low(w5)),
                        first: high(w5),
                        last: low(w6),
                        after: (flags & 2 != 0).then_some(high(w6)),
                        saturated: flags & 4 != 0,
                    }),
                });
            }
            if status & 2 != 0 {
                return None;
            }
        }
    }

    #[cfg(feature = "cosim")]
    #[unsafe(no_mangle)]
    extern "C" fn primas_main() -> ! {
        let mut start = || {
            // SAFETY: MMIO register of the co-simulated FIFO.
            unsafe { core::ptr::write_volatile((FIFO + 32) as *mut u32, 1) };
        };
        super::run_events(&mut uart_write, &instret, &mut start, &mut next_event, &|| fifo(0) >> 16);
        exit(0x5555)
    }

    #[panic_handler]
    fn panic(_: &core::panic::PanicInfo) -> ! {
        exit(0x3333)
    }
}
