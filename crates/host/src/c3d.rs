//! A C3D writer (the biomechanics file format, <https://www.c3d.org>): Intel byte order,
//! floating-point 3D data in millimetres, no analog channels.
//!
//! Layout: block 1 the header, blocks 2.. the parameter section (groups POINT, ANALOG,
//! TRIAL), then the data: per frame and marker `x, y, z, residual` as 32-bit floats, with
//! residual −1 (and x = y = z = 0) where the marker was not seen. Frame counts beyond the
//! header's 16 bits go in `TRIAL:ACTUAL_END_FIELD`; more than 255 markers continue their
//! labels in `POINT:LABELS2`, `LABELS3`, … as the standard says.

use anyhow::{Result, bail};

use crate::tracks::{Sheet, Trajectories};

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
fn parameters(t: &Sheet, data_start: u16) -> Vec<u8> {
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
    let markers = t.columns.len();
    let frames = t.rows;
    let labels: Vec<String> = t.columns.clone();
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
        let descriptions = (i * 255..i * 255 + chunk.len())
            .map(|k| {
                if t.labelled[k] { "primas marker".to_string() } else { format!("primas track {}", &t.columns[k][1..]) }
            })
            .collect();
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
    let mut file = header(&t.sheet())?;
    for positions in &t.positions {
        row(positions, &mut file);
    }
    let pad = padding(file.len());
    file.resize(file.len() + pad, 0);
    Ok(file)
}

/// The header and parameter blocks of a C3D file of `t`'s shape: what comes before the
/// frames' data.
pub fn header(t: &Sheet) -> Result<Vec<u8>> {
    if t.columns.len() > 255 * 8 {
        bail!("{} trajectories: more than this writer's 2040 C3D markers; export CSV instead", t.columns.len());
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
    word(&mut file, 2, t.columns.len() as u16);
    word(&mut file, 3, 0);
    word(&mut file, 4, 1);
    word(&mut file, 5, t.rows.min(65535) as u16);
    word(&mut file, 6, 0);
    file[12..16].copy_from_slice(&(-1.0f32).to_le_bytes());
    word(&mut file, 9, data_start);
    word(&mut file, 10, 0);
    file[20..24].copy_from_slice(&(t.rate_hz as f32).to_le_bytes());
    let mut params = vec![1, 0x50, param_blocks as u8, INTEL];
    params.extend(parameters(t, data_start));
    params.resize(param_blocks * BLOCK, 0);
    file.extend(params);
    Ok(file)
}

/// One frame's points as C3D float data (millimetres; residual −1 marks a missing point).
pub fn row(positions: &[Option<[f64; 3]>], out: &mut Vec<u8>) {
    for p in positions {
        let (xyz, residual) = match p {
            Some(p) => ([p[0] * 1e3, p[1] * 1e3, p[2] * 1e3], 0.0f32),
            None => ([0.0; 3], -1.0),
        };
        for v in xyz {
            out.extend_from_slice(&(v as f32).to_le_bytes());
        }
        out.extend_from_slice(&residual.to_le_bytes());
    }
}

/// Zero bytes that pad a file of `len` bytes to whole 512-byte blocks.
pub fn padding(len: usize) -> usize {
    len.div_ceil(BLOCK) * BLOCK - len
}

/// The 3D points of a C3D file.
#[derive(Clone, Debug, PartialEq)]
pub struct C3dPoints {
    /// `POINT:LABELS` (then `LABELS2`, …), trimmed; `POINT{k}` where the file has none.
    pub labels: Vec<String>,
    pub rate_hz: f64,
    /// The header's first frame number.
    pub first_frame: u32,
    /// `positions[frame][point]`, metres; `None` where the file marks the point invalid
    /// (negative residual, or x = y = z = 0).
    pub positions: Vec<Vec<Option<[f64; 3]>>>,
    /// What the file does not hold that it says it does (e.g. fewer frames than the header).
    pub warnings: Vec<String>,
}

/// Byte order and float format of the file, from the parameter section's processor type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Processor {
    Intel,
    Dec,
    Mips,
}

impl Processor {
    fn u16(self, b: &[u8]) -> u16 {
        if self == Processor::Mips { u16::from_be_bytes([b[0], b[1]]) } else { u16::from_le_bytes([b[0], b[1]]) }
    }

    fn i16(self, b: &[u8]) -> i16 {
        self.u16(b) as i16
    }

    fn f32(self, b: &[u8]) -> f32 {
        match self {
            Processor::Intel => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
            Processor::Mips => f32::from_be_bytes([b[0], b[1], b[2], b[3]]),
            // VAX F-floating: the high word first and an exponent bias of 129 (a factor 4).
            Processor::Dec => f32::from_le_bytes([b[2], b[3], b[0], b[1]]) / 4.0,
        }
    }
}

/// One parameter as read: its type (−1 char, 1 byte, 2 int16, 4 float), dimensions and data.
struct RawParameter {
    kind: i8,
    dims: Vec<usize>,
    data: Vec<u8>,
}

/// Reads the 3D points of a C3D file (Intel, DEC or MIPS; integer or float data; analog
/// samples skipped). `name` is only used in error messages.
pub fn read(bytes: &[u8], name: &str) -> Result<C3dPoints> {
    let fail = |what: String| anyhow::anyhow!("{name}: {what}");
    if bytes.len() < BLOCK || bytes[1] != 0x50 {
        return Err(fail("not a C3D file (no 0x50 key in the header's second byte)".into()));
    }
    let param_start = (usize::from(bytes[0]).max(1) - 1) * BLOCK;
    let section = bytes
        .get(param_start..param_start + 4)
        .ok_or_else(|| fail(format!("the parameter section (block {}) is past the end of the file", bytes[0])))?;
    let processor = match section[3] {
        84 => Processor::Intel,
        85 => Processor::Dec,
        86 => Processor::Mips,
        other => return Err(fail(format!("processor type {other} in the parameter section (84, 85 or 86 expected)"))),
    };
    let word = |index: usize| processor.u16(&bytes[2 * (index - 1)..2 * index]);
    let header_points = usize::from(word(2));
    let analog_per_frame = usize::from(word(3));
    let first_frame = u32::from(word(4));
    let last_frame = u32::from(word(5));
    let scale = processor.f32(&bytes[12..16]);
    let data_start = usize::from(word(9));
    let header_rate = processor.f32(&bytes[20..24]);

    let params = parameters_of(bytes, param_start, usize::from(section[2]), processor).map_err(fail)?;
    let get = |group: &str, p: &str| params.get(&(group.to_string(), p.to_string()));
    let int = |group: &str, p: &str| {
        get(group, p).filter(|r| r.kind == 2 && r.data.len() >= 2).map(|r| processor.u16(&r.data[..2]))
    };
    let float = |group: &str, p: &str| {
        get(group, p).filter(|r| r.kind == 4 && r.data.len() >= 4).map(|r| processor.f32(&r.data[..4]))
    };
    let strings = |r: &RawParameter| -> Vec<String> {
        let len = r.dims.first().copied().unwrap_or(0).max(1);
        r.data
            .chunks(len)
            .map(|c| String::from_utf8_lossy(c).trim_end_matches(['\0', ' ']).trim().to_string())
            .collect()
    };
    let points = int("POINT", "USED").map_or(header_points, usize::from);
    let scale = float("POINT", "SCALE").unwrap_or(scale);
    let rate = float("POINT", "RATE").unwrap_or(header_rate);
    if !(rate.is_finite() && rate > 0.0) {
        return Err(fail(format!("frame rate {rate} Hz (POINT:RATE / header word 11)")));
    }
    let data_start = int("POINT", "DATA_START").map_or(data_start, usize::from);
    let unit = get("POINT", "UNITS")
        .filter(|r| r.kind == -1)
        .and_then(|r| strings(r).into_iter().next())
        .unwrap_or_else(|| "mm".into());
    let to_metres = match unit.to_ascii_lowercase().as_str() {
        "mm" | "" => 1e-3,
        "cm" => 1e-2,
        "m" => 1.0,
        other => return Err(fail(format!("POINT:UNITS \"{other}\" (mm, cm or m expected)"))),
    };
    let mut labels = Vec::new();
    for k in 1.. {
        let key = if k == 1 { "LABELS".to_string() } else { format!("LABELS{k}") };
        let Some(r) = get("POINT", &key).filter(|r| r.kind == -1) else { break };
        labels.extend(strings(r));
    }
    labels.truncate(points);
    while labels.len() < points {
        labels.push(format!("POINT{}", labels.len() + 1));
    }
    let floats = scale < 0.0;
    let word_size = if floats { 4 } else { 2 };
    let frame_bytes = (4 * points + analog_per_frame) * word_size;
    let mut frames = (last_frame + 1).saturating_sub(first_frame) as usize;
    if let Some(end) = get("TRIAL", "ACTUAL_END_FIELD").filter(|r| r.kind == 2 && r.data.len() >= 4) {
        let start = get("TRIAL", "ACTUAL_START_FIELD").filter(|r| r.kind == 2 && r.data.len() >= 4);
        let field = |d: &[u8]| u32::from(processor.u16(&d[..2])) | (u32::from(processor.u16(&d[2..4])) << 16);
        let (s, e) = (start.map_or(first_frame, |s| field(&s.data)), field(&end.data));
        if e >= s && (e - s + 1) as usize > frames {
            frames = (e - s + 1) as usize;
        }
    }
    let start = data_start.max(1).saturating_sub(1) * BLOCK;
    let available = bytes.len().saturating_sub(start) / frame_bytes.max(1);
    let mut warnings = Vec::new();
    if frame_bytes == 0 && frames > 0 {
        // No points and no analog channels: the frames hold nothing, whatever count the
        // header gives (a damaged count would otherwise size billions of empty rows).
        warnings.push(format!("the header says {frames} frames of neither points nor analog samples: none read"));
        frames = 0;
    } else if available < frames {
        warnings.push(format!("the header says {frames} frames, the file holds {available}: the rest is missing"));
        frames = available;
    }
    let scale = f64::from(scale.abs());
    let mut positions = Vec::with_capacity(frames);
    for f in 0..frames {
        let Some(frame) = bytes.get(start + f * frame_bytes..start + (f + 1) * frame_bytes) else { break };
        let row = (0..points)
            .map(|p| {
                let at = |k: usize| {
                    let o = (4 * p + k) * word_size;
                    if floats {
                        f64::from(processor.f32(&frame[o..o + 4]))
                    } else {
                        f64::from(processor.i16(&frame[o..o + 2])) * scale
                    }
                };
                let (x, y, z, residual) = (at(0), at(1), at(2), at(3));
                let invalid =
                    residual < 0.0 || (x == 0.0 && y == 0.0 && z == 0.0) || ![x, y, z].iter().all(|v| v.is_finite());
                (!invalid).then_some([x * to_metres, y * to_metres, z * to_metres])
            })
            .collect();
        positions.push(row);
    }
    Ok(C3dPoints { labels, rate_hz: f64::from(rate), first_frame, positions, warnings })
}

/// The parameter section as `(GROUP, PARAMETER) → value`, names upper-cased.
fn parameters_of(
    bytes: &[u8],
    start: usize,
    blocks: usize,
    processor: Processor,
) -> std::result::Result<std::collections::HashMap<(String, String), RawParameter>, String> {
    let end = (start + blocks.max(1) * BLOCK).min(bytes.len());
    let mut groups = std::collections::HashMap::new();
    let mut raw = Vec::new();
    let mut at = start + 4;
    while at + 2 <= end {
        let name_len = usize::from((bytes[at] as i8).unsigned_abs());
        if name_len == 0 {
            break;
        }
        let id = bytes[at + 1] as i8;
        let name_end = at + 2 + name_len;
        if name_end + 2 > end {
            return Err(format!("parameter record at byte {at} runs past the parameter section"));
        }
        let name = String::from_utf8_lossy(&bytes[at + 2..name_end]).to_ascii_uppercase();
        let offset = processor.i16(&bytes[name_end..name_end + 2]);
        let body = name_end + 2;
        if id < 0 {
            groups.insert(id.unsigned_abs(), name);
        } else if id > 0 {
            let kind = *bytes.get(body).ok_or("parameter type past the end")? as i8;
            let ndims = usize::from(*bytes.get(body + 1).ok_or("parameter dimensions past the end")?);
            let dims: Vec<usize> = bytes
                .get(body + 2..body + 2 + ndims)
                .ok_or("parameter dimensions past the end")?
                .iter()
                .map(|&d| usize::from(d))
                .collect();
            let size = dims
                .iter()
                .try_fold(usize::from(kind.unsigned_abs()), |a, &d| a.checked_mul(d))
                .filter(|&s| s <= bytes.len())
                .ok_or_else(|| format!("parameter {name} at byte {at}: dimensions {dims:?} larger than the file"))?;
            let data_start = body + 2 + ndims;
            let data = bytes
                .get(data_start..data_start + size)
                .ok_or_else(|| {
                    format!("parameter {name} at byte {at}: its {size} bytes of data run past the end of the file")
                })?
                .to_vec();
            raw.push((id as u8, name, RawParameter { kind, dims, data }));
        }
        if offset <= 0 {
            break;
        }
        at = name_end + offset as usize;
    }
    Ok(raw
        .into_iter()
        .map(|(g, name, p)| ((groups.get(&g).cloned().unwrap_or_else(|| format!("GROUP{g}")), name), p))
        .collect())
}
