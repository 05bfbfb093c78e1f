//! Prints the edge events firmware-core's scanner makes of grey lines: the reference the
//! FPGA edge encoder (`fpga/edge_encoder.py`) is checked against, field for field.
//!
//! Usage: `scan_events 8|16 < LINES`, each input line `LINE THRESHOLD SATURATION N P0 … PN−1`.
//! Each output line is one run's [`EdgeEvent::with_grey`]: `line leading trailing weight
//! weight_x before_valid before first last after_valid after saturated` (a missing neighbour
//! as `0 0`). A line longer than 65,535 pixels is cut there, as the scanner cuts it.

use std::io::{Read, Write};

use primas_firmware_core::scan::{scan_line_u8, scan_line_u16};
use primas_firmware_core::{EdgeEvent, Run, RunSink};

struct Runs(Vec<Run>);

impl RunSink for Runs {
    fn push_run(&mut self, run: Run) -> bool {
        self.0.push(run);
        true
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let bits: u32 = std::env::args().nth(1).ok_or("usage: scan_events 8|16 < LINES")?.parse()?;
    if bits != 8 && bits != 16 {
        return Err(format!("{bits}-bit pixels: give 8 or 16").into());
    }
    let mut text = String::new();
    std::io::stdin().read_to_string(&mut text)?;
    let numbers: Vec<u32> = text.split_ascii_whitespace().map(str::parse).collect::<Result<_, _>>()?;
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    let mut at = 0;
    while at < numbers.len() {
        let header = numbers.get(at..at + 4).ok_or("a line's LINE THRESHOLD SATURATION N is cut short")?;
        let (line, n) = (u16::try_from(header[0])?, usize::try_from(header[3])?);
        let values = numbers.get(at + 4..at + 4 + n).ok_or(format!("line {line}: fewer than {n} pixels"))?;
        at += 4 + n;
        let pixels: Vec<u16> = values.iter().map(|&p| u16::try_from(p)).collect::<Result<_, _>>()?;
        let (threshold, saturation) = (u16::try_from(header[1])?, u16::try_from(header[2])?);
        let mut runs = Runs(Vec::new());
        if bits == 8 {
            let narrow: Vec<u8> = pixels.iter().map(|&p| u8::try_from(p)).collect::<Result<_, _>>()?;
            scan_line_u8(&narrow, u8::try_from(threshold)?, u8::try_from(saturation)?, &mut runs);
        } else {
            scan_line_u16(&pixels, threshold, saturation, &mut runs);
        }
        let cut = &pixels[..pixels.len().min(usize::from(u16::MAX))];
        for run in &runs.0 {
            let e = EdgeEvent::with_grey(line, run, cut);
            let g = e.grey.ok_or("an event without grey values")?;
            let (bv, b) = g.before.map_or((0, 0), |b| (1, b));
            let (av, a) = g.after.map_or((0, 0), |a| (1, a));
            writeln!(
                out,
                "{line} {} {} {} {} {bv} {b} {} {} {av} {a} {}",
                e.leading,
                e.trailing,
                g.weight,
                g.weight_x,
                g.first,
                g.last,
                u8::from(g.saturated)
            )?;
        }
    }
    Ok(())
}
