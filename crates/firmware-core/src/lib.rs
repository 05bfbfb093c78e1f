//! The code that runs inside the PRIMAS box: per video line, threshold the pixels and find
//! the leading and trailing edge of every bright run (paper, "Hardware").
//!
//! `no_std`, no allocation, no floating point. Run merging, the eq. 1 centres and the wire
//! format follow in this crate (see the firmware issue).
#![no_std]

/// One bright run on a video line: pixels `start..end` are at or above the threshold.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Run {
    /// Column of the first bright pixel (the leading edge).
    pub start: u16,
    /// One past the last bright pixel (the trailing edge, paper's `x_i`).
    pub end: u16,
}

impl Run {
    /// Number of bright pixels (the paper's `dx_i`).
    pub fn len(&self) -> u16 {
        self.end - self.start
    }

    /// True for an empty run (never produced by [`find_runs`]).
    pub fn is_empty(&self) -> bool {
        self.end == self.start
    }
}

/// Finds the bright runs of one line (`pixel >= threshold`) and writes them to `out`.
///
/// Returns the number of runs written and whether more runs existed than `out` holds
/// (overflow is flagged, never a crash). Lines longer than `u16::MAX` pixels are truncated
/// and flagged the same way.
pub fn find_runs(line: &[u8], threshold: u8, out: &mut [Run]) -> (usize, bool) {
    let (line, mut overflow) = if line.len() > usize::from(u16::MAX) {
        (&line[..usize::from(u16::MAX)], true)
    } else {
        (line, false)
    };
    let mut count = 0;
    let mut start: Option<u16> = None;
    for (x, &p) in line.iter().enumerate() {
        let bright = p >= threshold;
        match (bright, start) {
            (true, None) => start = Some(x as u16),
            (false, Some(s)) => {
                push(
                    out,
                    &mut count,
                    &mut overflow,
                    Run {
                        start: s,
                        end: x as u16,
                    },
                );
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        push(
            out,
            &mut count,
            &mut overflow,
            Run {
                start: s,
                end: line.len() as u16,
            },
        );
    }
    (count, overflow)
}

fn push(out: &mut [Run], count: &mut usize, overflow: &mut bool, run: Run) {
    if let Some(slot) = out.get_mut(*count) {
        *slot = run;
        *count += 1;
    } else {
        *overflow = true;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_at_edges_and_overflow() {
        let line = [200u8, 10, 10, 90, 90, 10, 255];
        let mut out = [Run::default(); 4];
        let (n, over) = find_runs(&line, 50, &mut out);
        assert_eq!((n, over), (3, false));
        assert_eq!(
            out[..3],
            [
                Run { start: 0, end: 1 },
                Run { start: 3, end: 5 },
                Run { start: 6, end: 7 }
            ]
        );
        let mut small = [Run::default(); 2];
        assert_eq!(find_runs(&line, 50, &mut small), (2, true));
        assert_eq!(find_runs(&[], 50, &mut small), (0, false));
    }
}
