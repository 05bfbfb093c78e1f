//! A C3D writer (the biomechanics file format, <https://www.c3d.org>): Intel byte order,
//! floating-point 3D data in millimetres, no analog channels.
//!
//! Layout: block 1 the header, blocks 2.. the parameter section (groups POINT, ANALOG,
//! TRIAL), then the data: per frame and marker `x, y, z, residual` as 32-bit floats, with
//! residual −1 (and x = y = z = 0) where the marker was not seen. Frame counts beyond the
//! header's 16 bits go in `TRIAL:ACTUAL_END_FIELD`; more than 255 markers continue their
//! labels in `POINT:LABELS2`, `LABELS3`, … as the standard says.

use anyhow::{Result, bail};

use crate::tracks::Trajectories;

const BLOCK: usize = 512;
/// The processor type of the parameter section: 84 = Intel (little endian, IEEE floats).
const INTEL: u8 = 84;

/// One parameter's data.
enum Value {
    Int(Vec<i16>, Vec<u8>),
    Float(Vec<f32>, Vec<u8>),
    /// Strings padded to one length: dims `[length, count]` (or `[length]` for one).
    Chars(Vec<String>, bool),
}

struct Parameter {
    name: &'static str,
    value: Value,
}

fn group_record(out: &mut Vec<u8>, id: i8, name: &str, last: bool) {
    out.push(name.len() as u8);
    out.push((-id) as u8);
    out.extend_from_slice(name.as_bytes());
    let offset: i16 = if last { 0 } else { 3 };
    out.extend_from_slice(&offset.to_le_bytes());
    out.push(0); // no description
}

fn parameter_record(out: &mut Vec<u8>, group: i8, p: &Parameter, last: bool) {
    let (kind, dims, data): (i8, Vec<u8>, Vec<u8>) = match &p.value {
        Value::Int(v, dims) => (2, dims.clone(), v.iter().flat_map(|x| x.to_le_bytes()).collect()),
        Value::Float(v, dims) => (4, dims.clone(), v.iter().flat_map(|x| x.to_le_bytes()).collect()),
        Value::Chars(strings, array) => {
            let len = strings.iter().map(String::len).max().unwrap_or(0).max(1);
            let data = strings.iter().flat_map(|s| format!("{s:<len$}").into_bytes()).collect();
            let dims = if *array { vec![len as u8, strings.len() as u8] } else { vec![len as u8] };
            (-1, dims, data)
        }
    };
    out.push(p.name.len() as u8);
    out.push(group as u8);
    out.extend_from_slice(p.name.as_bytes());
    let offset = 2 + 1 + 1 + dims.len() + data.len() + 1;
    let offset: i16 = if last { 0 } else { offset as i16 };
    out.extend_from_slice(&offset.to_le_bytes());
    out.push(kind as u8);
    out.push(dims.len() as u8);
    out.extend_from_slice(&dims);
    out.extend_from_slice(&data);
    out.push(0); // no description
}

fn scalar_int(name: &'static str, v: i16) -> Parameter {
    Parameter { name, value: Value::Int(vec![v], Vec::new()) }
}

fn scalar_float(name: &'static str, v: f32) -> Parameter {
    Parameter { name, value: Value::Float(vec![v], Vec::new()) }
}

/// The parameter section (without padding) for a file whose data starts at `data_start`.
fn parameters(t: &Trajectories, data_start: u16) -> Vec<u8> {
    const LABEL_NAMES: [&str; 8] =
        ["LABELS", "LABELS2", "LABELS3", "LABELS4", "LABELS5", "LABELS6", "LABELS7", "LABELS8"];
    const DESCRIPTION_NAMES: [&str; 8] = [
        "DESCRIPTIONS",
        "DESCRIPTIONS2",
        "DESCRIPTIONS3",
        "DESCRIPTIONS4",
        "DESCRIPTIONS5",
        "DESCRIPTIONS6",
        "DESCRIPTIONS7",
        "DESCRIPTIONS8",
    ];
    let markers = t.tracks.len();
    let frames = t.frames.len();
    let labels: Vec<String> = (0..markers).map(|k| t.label(k)).collect();
    let mut point = vec![
        scalar_int("USED", markers as i16),
        scalar_float("SCALE", -1.0),
        scalar_float("RATE", t.rate_hz as f32),
        scalar_int("DATA_START", data_start as i16),
        // An unsigned 16-bit count stored in a signed word, as readers expect.
        scalar_int("FRAMES", frames.min(65535) as u16 as i16),
        Parameter { name: "UNITS", value: Value::Chars(vec!["mm".into()], false) },
    ];
    for (i, chunk) in labels.chunks(255).enumerate() {
        point.push(Parameter { name: LABEL_NAMES[i], value: Value::Chars(chunk.to_vec(), true) });
        let descriptions = chunk.iter().map(|l| format!("primas track {}", &l[1..])).collect();
        point.push(Parameter { name: DESCRIPTION_NAMES[i], value: Value::Chars(descriptions, true) });
    }
    let analog = vec![scalar_int("USED", 0), scalar_float("RATE", 0.0)];
    let f = frames as u32;
    let trial = vec![
        Parameter { name: "ACTUAL_START_FIELD", value: Value::Int(vec![1, 0], vec![2]) },
        Parameter {
            name: "ACTUAL_END_FIELD",
            value: Value::Int(vec![(f & 0xffff) as u16 as i16, (f >> 16) as u16 as i16], vec![2]),
        },
    ];
    let mut out = Vec::new();
    let groups: [(i8, &str, Vec<Parameter>); 3] = [(1, "POINT", point), (2, "ANALOG", analog), (3, "TRIAL", trial)];
    for (id, name, _) in &groups {
        group_record(&mut out, *id, name, false);
    }
    let count: usize = groups.iter().map(|g| g.2.len()).sum();
    let mut written = 0;
    for (id, _, params) in &groups {
        for p in params {
            written += 1;
            parameter_record(&mut out, *id, p, written == count);
        }
    }
    out
}

/// The whole C3D file.
pub fn write(t: &Trajectories) -> Result<Vec<u8>> {
    if t.tracks.len() > 255 * 8 {
        bail!("{} tracks: more than this writer's 2040 C3D markers; export CSV instead", t.tracks.len());
    }
    if t.tracks.len() > i16::MAX as usize {
        bail!("too many tracks for C3D");
    }
    // The parameter section's size does not depend on DATA_START's value.
    let param_len = 4 + parameters(t, 0).len();
    let param_blocks = param_len.div_ceil(BLOCK);
    let data_start = (2 + param_blocks) as u16;
    let mut file = vec![0u8; BLOCK];
    file[0] = 2;
    file[1] = 0x50;
    let word = |file: &mut Vec<u8>, index: usize, v: u16| {
        file[2 * (index - 1)..2 * index].copy_from_slice(&v.to_le_bytes());
    };
    let frames = t.frames.len();
    word(&mut file, 2, t.tracks.len() as u16);
    word(&mut file, 3, 0);
    word(&mut file, 4, 1);
    word(&mut file, 5, frames.min(65535) as u16);
    word(&mut file, 6, 0);
    file[12..16].copy_from_slice(&(-1.0f32).to_le_bytes());
    word(&mut file, 9, data_start);
    word(&mut file, 10, 0);
    file[20..24].copy_from_slice(&(t.rate_hz as f32).to_le_bytes());
    let mut params = vec![1, 0x50, param_blocks as u8, INTEL];
    params.extend(parameters(t, data_start));
    params.resize(param_blocks * BLOCK, 0);
    file.extend(params);
    for row in &t.positions {
        for p in row {
            let (xyz, residual) = match p {
                Some(p) => ([p[0] * 1e3, p[1] * 1e3, p[2] * 1e3], 0.0f32),
                None => ([0.0; 3], -1.0),
            };
            for v in xyz {
                file.extend_from_slice(&(v as f32).to_le_bytes());
            }
            file.extend_from_slice(&residual.to_le_bytes());
        }
    }
    let padded = file.len().div_ceil(BLOCK) * BLOCK;
    file.resize(padded, 0);
    Ok(file)
}
