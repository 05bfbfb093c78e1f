//! A server for the Qualisys Track Manager real-time protocol (little-endian port, protocol
//! versions 1.1–1.25), so that programs written against Qualisys' SDKs receive our live 3D.
//!
//! # Packets
//! `size u32 (header included), type u32`, then the body. Types: 0 error, 1 command, 2 XML,
//! 3 data, 4 no more data, 6 event; command, error and XML bodies are NUL-terminated text.
//! A data body is `timestamp i64 (µs), frame u32, component count u32`, then per component
//! `size u32 (its 8-byte header included), type u32` and its data.
//!
//! # Supported
//! * on connect: the command `QTM RT Interface connected`;
//! * `Version 1.x` (`Version set to 1.x`; other versions get the error `Version NOT supported`),
//!   `QTMVersion`, `ByteOrder`, `GetState` (event `Connected`);
//! * `GetParameters` with `All`, `General` (frequency, one `Camera` per camera with its
//!   marker resolution in 1/64 px: the 2D settings) and `3D` (the tracker's labels `T<id>` in
//!   slot order: at most 256 slots, a new track taking the slot of the track gone longest,
//!   so that hours of tracks keep the frames small; with a marker set, its names); other
//!   groups are left out of the XML;
//! * `StreamFrames AllFrames | Frequency:n | FrequencyDivisor:n [UDP[:address]:port]
//!   components` and `StreamFrames Stop`, `GetCurrentFrame components`, with the components
//!   `3D` (type 1: x y z f32 mm per label slot, NaN where not seen), `3DRes` (9: + residual
//!   px), `3DNoLabels` (2: x y z f32 + id u32 = track id), `3DNoLabelsRes` (10), `2D` and
//!   `2DLin` (7 / 8: per camera `count i32, status u8`, markers `x i32, y i32` in 1/64 px and
//!   `diameter_x, diameter_y u16` in 1/64 px from the area);
//! * with a marker set (`--markerset`): `3D` by the set's marker names, and the rigid bodies
//!   as `6D` (5: x y z mm, then the rotation matrix column by column, 9 f32), `6DRes` (11:
//!   the same and the RMS in mm), `6DEuler` (6: x y z, then angles about the body's x, y, z
//!   axes in degrees), `6DEulerRes` (12); NaN for a body not seen; `GetParameters 6D` names
//!   the bodies with their points and colours;
//! * everything else gets the protocol's error packet (`Command not supported` or
//!   `Parse error`), and the connection stays up;
//! * limits: at most [`MAX_CLIENTS`] clients (one more gets `Too many clients`), commands of
//!   at most [`MAX_COMMAND_BYTES`] (`Command too long`, then the connection closes), and each
//!   client's queue holds at most 64 frames (a slow client loses frames, counted).

use std::fmt::Write as _;
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use anyhow::{Context, Result};

use crate::live::{CLIENT_QUEUE, Client, LiveFrame, LiveState, Outgoing};

const ERROR: u32 = 0;
const COMMAND: u32 = 1;
const XML: u32 = 2;
const DATA: u32 = 3;
const NO_MORE_DATA: u32 = 4;
const EVENT: u32 = 6;
/// Kernel send buffer per client.
const SEND_BUFFER_BYTES: usize = 64 * 1024;
/// Clients served at once; one more gets the error `Too many clients` and is closed.
pub const MAX_CLIENTS: usize = 32;
/// The longest command a client may send (its packet body); a longer one gets
/// `Command too long` and the connection is closed (it cannot be resynchronised).
pub const MAX_COMMAND_BYTES: usize = 64 * 1024;
/// The default little-endian port of QTM.
pub const DEFAULT_PORT: u16 = 22223;

fn packet(kind: u32, body: &[u8]) -> Vec<u8> {
    let mut p = Vec::with_capacity(8 + body.len());
    p.extend_from_slice(&((8 + body.len()) as u32).to_le_bytes());
    p.extend_from_slice(&kind.to_le_bytes());
    p.extend_from_slice(body);
    p
}

fn text(kind: u32, s: &str) -> Vec<u8> {
    let mut body = s.as_bytes().to_vec();
    body.push(0);
    packet(kind, &body)
}

/// A data component the server can send.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Component {
    ThreeD,
    ThreeDRes,
    ThreeDNoLabels,
    ThreeDNoLabelsRes,
    TwoD,
    TwoDLin,
    SixD,
    SixDRes,
    SixDEuler,
    SixDEulerRes,
}

impl Component {
    fn parse(s: &str) -> Option<Self> {
        Some(match s.to_ascii_lowercase().as_str() {
            "3d" => Component::ThreeD,
            "3dres" => Component::ThreeDRes,
            "3dnolabels" => Component::ThreeDNoLabels,
            "3dnolabelsres" => Component::ThreeDNoLabelsRes,
            "2d" => Component::TwoD,
            "2dlin" => Component::TwoDLin,
            "6d" => Component::SixD,
            "6dres" => Component::SixDRes,
            "6deuler" => Component::SixDEuler,
            "6deulerres" => Component::SixDEulerRes,
            _ => return None,
        })
    }

    fn type_id(self) -> u32 {
        match self {
            Component::ThreeD => 1,
            Component::ThreeDNoLabels => 2,
            Component::TwoD => 7,
            Component::TwoDLin => 8,
            Component::ThreeDRes => 9,
            Component::ThreeDNoLabelsRes => 10,
            Component::SixD => 5,
            Component::SixDEuler => 6,
            Component::SixDRes => 11,
            Component::SixDEulerRes => 12,
        }
    }
}

/// Encodes a data packet of `frame` with `components`; `labels` is the slot count.
pub fn data_packet(frame: &LiveFrame, components: &[Component], labels: usize) -> Vec<u8> {
    let mut out = Vec::new();
    write_data_packet(frame, components, labels, &mut out);
    out
}

/// [`data_packet`] into `out` (cleared first): a client's writer reuses one buffer for
/// every frame it sends, so serving allocates nothing per frame.
pub fn write_data_packet(frame: &LiveFrame, components: &[Component], labels: usize, out: &mut Vec<u8>) {
    /// Writes `v` at `at` (a size reserved before its contents were known).
    fn patch(out: &mut [u8], at: usize, v: u32) {
        out[at..at + 4].copy_from_slice(&v.to_le_bytes());
    }
    let f32s = |out: &mut Vec<u8>, v: f64| out.extend_from_slice(&(v as f32).to_le_bytes());
    out.clear();
    out.extend_from_slice(&[0; 4]); // the packet's size, patched at the end
    out.extend_from_slice(&DATA.to_le_bytes());
    out.extend_from_slice(&(frame.timestamp_us as i64).to_le_bytes());
    out.extend_from_slice(&frame.frame.to_le_bytes());
    out.extend_from_slice(&(components.len() as u32).to_le_bytes());
    for &c in components {
        let component = out.len();
        out.extend_from_slice(&[0; 4]); // the component's size, patched below
        out.extend_from_slice(&c.type_id().to_le_bytes());
        match c {
            Component::ThreeD | Component::ThreeDRes => {
                out.extend_from_slice(&(labels as u32).to_le_bytes());
                out.extend_from_slice(&[0; 4]); // drop rate, out-of-sync rate
                // Every slot NaN (not seen), then the frame's markers written into theirs.
                let stride = if c == Component::ThreeDRes { 16 } else { 12 };
                let slots = out.len();
                for _ in 0..labels * stride / 4 {
                    out.extend_from_slice(&f32::NAN.to_le_bytes());
                }
                for (slot, m) in &frame.points {
                    if *slot < labels {
                        let at = slots + slot * stride;
                        for (k, v) in m.position.iter().enumerate() {
                            out[at + 4 * k..at + 4 * k + 4].copy_from_slice(&((v * 1e3) as f32).to_le_bytes());
                        }
                        if c == Component::ThreeDRes {
                            out[at + 12..at + 16].copy_from_slice(&(m.rms_px as f32).to_le_bytes());
                        }
                    }
                }
            }
            Component::ThreeDNoLabels | Component::ThreeDNoLabelsRes => {
                out.extend_from_slice(&(frame.points.len() as u32).to_le_bytes());
                out.extend_from_slice(&[0; 4]);
                for (_, m) in &frame.points {
                    for v in m.position {
                        f32s(out, v * 1e3);
                    }
                    out.extend_from_slice(&(m.track as u32).to_le_bytes());
                    if c == Component::ThreeDNoLabelsRes {
                        f32s(out, m.rms_px);
                    }
                }
            }
            Component::TwoD | Component::TwoDLin => {
                out.extend_from_slice(&(frame.centres.len() as u32).to_le_bytes());
                out.extend_from_slice(&[0; 4]);
                for cam in &frame.centres {
                    let markers = cam.as_ref().map_or(&[][..], |c| &c.markers[..]);
                    out.extend_from_slice(&(markers.len() as i32).to_le_bytes());
                    out.push(cam.as_ref().map_or(0, |c| c.status));
                    for m in markers {
                        let diameter = (2.0 * (f64::from(m.2) / std::f64::consts::PI).sqrt() * 64.0).round() as u16;
                        out.extend_from_slice(&((m.0 * 64.0).round() as i32).to_le_bytes());
                        out.extend_from_slice(&((m.1 * 64.0).round() as i32).to_le_bytes());
                        out.extend_from_slice(&diameter.to_le_bytes());
                        out.extend_from_slice(&diameter.to_le_bytes());
                    }
                }
            }
            Component::SixD | Component::SixDRes | Component::SixDEuler | Component::SixDEulerRes => {
                let euler = matches!(c, Component::SixDEuler | Component::SixDEulerRes);
                let residual = matches!(c, Component::SixDRes | Component::SixDEulerRes);
                out.extend_from_slice(&(frame.bodies.len() as u32).to_le_bytes());
                out.extend_from_slice(&[0; 4]); // 2D drop rate, out-of-sync rate
                for b in &frame.bodies {
                    let Some(b) = b else {
                        // Not seen: NaN throughout, as QTM sends a body it cannot find.
                        let n = 3 + if euler { 3 } else { 9 } + usize::from(residual);
                        for _ in 0..n {
                            f32s(out, f64::NAN);
                        }
                        continue;
                    };
                    for v in b.position {
                        f32s(out, v * 1e3);
                    }
                    if euler {
                        for v in b.euler_xyz_deg {
                            f32s(out, v);
                        }
                    } else {
                        // The rotation matrix column by column, as QTM sends it.
                        let r = rotation_matrix(b.rotation_xyzw);
                        for col in 0..3 {
                            for row in 0..3 {
                                f32s(out, r[row][col]);
                            }
                        }
                    }
                    if residual {
                        f32s(out, b.rms_m * 1e3);
                    }
                }
            }
        }
        let size = (out.len() - component) as u32;
        patch(out, component, size);
    }
    let size = out.len() as u32;
    patch(out, 0, size);
}

/// The rotation matrix `[row][column]` of a unit quaternion `[x, y, z, w]`.
fn rotation_matrix(q: [f64; 4]) -> [[f64; 3]; 3] {
    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]));
    let m = q.to_rotation_matrix();
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

/// The `GetParameters` XML for the requested groups.
fn parameters_xml(state: &LiveState, version: &str, groups: &[String]) -> String {
    let all = groups.iter().any(|g| g == "all");
    let want = |g: &str| all || groups.iter().any(|x| x == g);
    let mut xml = format!("<QTM_Parameters_Ver_{version}>");
    if want("general") {
        let _ = write!(
            xml,
            "<General><Frequency>{}</Frequency><Capture_Time>0.000000</Capture_Time>\
             <Start_On_External_Trigger>false</Start_On_External_Trigger>",
            state.rate_hz().round()
        );
        for (i, c) in state.cameras.iter().enumerate() {
            let centre = c.exterior.centre() * 1e3;
            let r = c.exterior.rotation.inverse(); // camera → world
            let _ = write!(
                xml,
                "<Camera><ID>{}</ID><Model>PRIMAS {}</Model><Serial>{i}</Serial><Mode>Marker</Mode>\
                 <Position><X>{:.6}</X><Y>{:.6}</Y><Z>{:.6}</Z>",
                i + 1,
                c.name,
                centre.x,
                centre.y,
                centre.z
            );
            for col in 0..3 {
                for row in 0..3 {
                    let _ =
                        write!(xml, "<Rot_{}_{}>{:.6}</Rot_{}_{}>", row + 1, col + 1, r[(row, col)], row + 1, col + 1);
                }
            }
            let _ = write!(
                xml,
                "</Position><Marker_Res><Width>{}</Width><Height>{}</Height></Marker_Res>\
                 <Marker_FOV><Left>0</Left><Top>0</Top><Right>{}</Right><Bottom>{}</Bottom></Marker_FOV></Camera>",
                c.width * 64,
                c.height * 64,
                c.width.saturating_sub(1),
                c.height.saturating_sub(1)
            );
        }
        xml.push_str("</General>");
    }
    if want("3d") {
        let labels = state.labels.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let _ = write!(xml, "<The_3D><AxisUpwards>+Z</AxisUpwards><Labels>{}</Labels>", labels.len());
        for l in labels.iter() {
            let _ = write!(
                xml,
                "<Label><Name>{}</Name><RGBColor>65280</RGBColor><Trajectory_Type>Measured</Trajectory_Type></Label>",
                xml_escape(l)
            );
        }
        xml.push_str("</The_3D>");
    }
    if want("6d") {
        let _ = write!(xml, "<The_6D><Bodies>{}</Bodies>", state.bodies.len());
        let segments = state.markerset.as_ref().map(|s| s.segments.as_slice()).unwrap_or_default();
        for (i, seg) in segments.iter().enumerate() {
            // A colour per body from a small palette (QTM's RGBColor is 0xBBGGRR).
            const PALETTE: [u32; 6] = [0x0000ff, 0x00ff00, 0xff0000, 0x00ffff, 0xff00ff, 0xffff00];
            let colour = PALETTE[i % PALETTE.len()];
            let _ = write!(
                xml,
                "<Body><Name>{}</Name><Enabled>true</Enabled><RGBColor>{colour}</RGBColor>\
                 <Color R=\"{}\" G=\"{}\" B=\"{}\"/><MaximumResidual>{:.3}</MaximumResidual><Points>",
                xml_escape(&seg.name),
                colour & 0xff,
                (colour >> 8) & 0xff,
                (colour >> 16) & 0xff,
                seg.tolerance * 1e3
            );
            for (name, p) in seg.markers.iter().zip(&seg.positions) {
                let _ = write!(
                    xml,
                    "<Point X=\"{:.4}\" Y=\"{:.4}\" Z=\"{:.4}\" Virtual=\"0\" PhysicalId=\"0\" Name=\"{}\"/>",
                    p[0] * 1e3,
                    p[1] * 1e3,
                    p[2] * 1e3,
                    xml_escape(name)
                );
            }
            xml.push_str("</Points></Body>");
        }
        xml.push_str("</The_6D>");
    }
    let _ = write!(xml, "</QTM_Parameters_Ver_{version}>");
    xml
}

/// How a client streams.
#[derive(Clone, Debug, Default)]
pub struct Stream {
    components: Vec<Component>,
    /// Send every n-th frame.
    divisor: u32,
    udp: Option<SocketAddr>,
}

/// The QTM RT server: accepts clients until the process ends.
#[derive(Debug)]
pub struct QtmServer {
    pub address: SocketAddr,
}

impl QtmServer {
    /// Binds `address` (loopback unless the user names another) and serves `state`.
    pub fn start(address: SocketAddr, state: Arc<LiveState>) -> Result<Self> {
        let listener = TcpListener::bind(address).with_context(|| format!("binding the QTM RT server to {address}"))?;
        let address = listener.local_addr()?;
        let connected = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        std::thread::spawn(move || {
            for mut stream in listener.incoming().flatten() {
                // A full server says so and closes: clients cannot exhaust its threads.
                if connected.load(Ordering::Relaxed) >= MAX_CLIENTS {
                    let _ = stream.write_all(&text(ERROR, &format!("Too many clients ({MAX_CLIENTS} connected)")));
                    continue;
                }
                connected.fetch_add(1, Ordering::Relaxed);
                let (state, connected) = (state.clone(), connected.clone());
                std::thread::spawn(move || {
                    let _ = serve(stream, &state);
                    connected.fetch_sub(1, Ordering::Relaxed);
                });
            }
        });
        Ok(QtmServer { address })
    }
}

/// Serves one client until it leaves. Its errors are plain I/O errors: a client leaving
/// ends in one every time, and nothing reads them (an `anyhow` error would capture a
/// backtrace for each when `RUST_BACKTRACE` is set).
fn serve(mut tcp: TcpStream, state: &Arc<LiveState>) -> std::io::Result<()> {
    let peer = tcp.peer_addr().map(|a| a.to_string()).unwrap_or_default();
    tcp.set_nodelay(true)?;
    // A bounded kernel send buffer: a client that stops reading fills it (and then its
    // queue) quickly, and its frames are dropped and counted instead of piling up in memory.
    socket2::SockRef::from(&tcp).set_send_buffer_size(SEND_BUFFER_BYTES)?;
    tcp.write_all(&text(COMMAND, "QTM RT Interface connected"))?;
    let (queue, outgoing) = std::sync::mpsc::sync_channel::<Outgoing>(CLIENT_QUEUE);
    let streaming = Arc::new(AtomicBool::new(false));
    let alive = Arc::new(AtomicBool::new(true));
    let dropped = Arc::new(AtomicU64::new(0));
    let sent = Arc::new(AtomicU64::new(0));
    let spec = Arc::new(Mutex::new(Stream::default()));
    state.clients.lock().unwrap_or_else(std::sync::PoisonError::into_inner).push(Client {
        queue: queue.clone(),
        streaming: streaming.clone(),
        dropped: dropped.clone(),
        sent: sent.clone(),
        alive: alive.clone(),
        peer: peer.clone(),
    });
    // The writer: replies and frames in order, to TCP or the client's UDP port.
    let mut writer = tcp.try_clone()?;
    let writer_spec = spec.clone();
    let writer_state = state.clone();
    let writer_alive = alive.clone();
    let writer_sent = sent.clone();
    let writer_streaming = streaming.clone();
    let writer_thread = std::thread::spawn(move || {
        let udp = UdpSocket::bind("0.0.0.0:0").ok();
        let mut count: u64 = 0;
        let mut packet_buffer = Vec::new();
        for item in outgoing {
            let ok = match item {
                Outgoing::Reply(bytes) => writer.write_all(&bytes).is_ok(),
                // Frames queued before a `StreamFrames Stop` are not sent after it.
                Outgoing::Frame(_) if !writer_streaming.load(Ordering::Relaxed) => true,
                Outgoing::Frame(frame) => {
                    count += 1;
                    let udp_to = {
                        let s = writer_spec.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
                        if s.components.is_empty() || !count.is_multiple_of(u64::from(s.divisor.max(1))) {
                            continue;
                        }
                        let labels =
                            writer_state.labels.lock().unwrap_or_else(std::sync::PoisonError::into_inner).len();
                        write_data_packet(&frame, &s.components, labels, &mut packet_buffer);
                        s.udp
                    };
                    let ok = match (udp_to, &udp) {
                        (Some(addr), Some(sock)) => sock.send_to(&packet_buffer, addr).is_ok(),
                        _ => writer.write_all(&packet_buffer).is_ok(),
                    };
                    if ok {
                        writer_sent.fetch_add(1, Ordering::Relaxed);
                        writer_state
                            .sent_latency
                            .lock()
                            .unwrap_or_else(std::sync::PoisonError::into_inner)
                            .add(frame.received.elapsed().as_secs_f64());
                    }
                    ok
                }
            };
            if !ok {
                break;
            }
        }
        writer_alive.store(false, Ordering::Relaxed);
    });
    let mut version = "1.25".to_string();
    let gone = |_| std::io::Error::from(std::io::ErrorKind::BrokenPipe);
    let result = (|| -> std::io::Result<()> {
        loop {
            let mut header = [0u8; 8];
            tcp.read_exact(&mut header)?;
            let size = u32::from_le_bytes([header[0], header[1], header[2], header[3]]) as usize;
            let kind = u32::from_le_bytes([header[4], header[5], header[6], header[7]]);
            if !(8..=8 + MAX_COMMAND_BYTES).contains(&size) {
                let why = if size < 8 {
                    "Parse error".to_string()
                } else {
                    format!("Command too long ({} bytes; at most {MAX_COMMAND_BYTES})", size - 8)
                };
                // Written here, not queued: the connection closes right after.
                let _ = tcp.write_all(&text(ERROR, &why));
                return Err(std::io::Error::new(std::io::ErrorKind::InvalidData, "bad packet size"));
            }
            let mut body = vec![0u8; size - 8];
            tcp.read_exact(&mut body)?;
            if kind != COMMAND {
                queue.send(Outgoing::Reply(text(ERROR, "Command not supported"))).map_err(gone)?;
                continue;
            }
            let line = String::from_utf8_lossy(&body).trim_end_matches('\0').trim().to_string();
            let reply = match handle_command(&line, &mut version, state, tcp.peer_addr().ok()) {
                Effect::Reply(r) => Some(r),
                Effect::Stop => {
                    streaming.store(false, Ordering::Relaxed);
                    None
                }
                Effect::Start(s) => {
                    *spec.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = s;
                    streaming.store(true, Ordering::Relaxed);
                    None
                }
            };
            if let Some(r) = reply {
                queue.send(Outgoing::Reply(r)).map_err(gone)?;
            }
        }
    })();
    alive.store(false, Ordering::Relaxed);
    streaming.store(false, Ordering::Relaxed);
    drop(queue);
    // Our entry holds the queue's other sender: forget it so that the writer thread ends now,
    // not at the next broadcast frame.
    state.prune_clients();
    let _ = tcp.shutdown(std::net::Shutdown::Both);
    let _ = writer_thread.join();
    let _ = peer;
    result
}

/// Text for an XML element or attribute.
fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// What a command does to its client's session.
#[derive(Clone, Debug)]
pub enum Effect {
    /// Send these bytes back.
    Reply(Vec<u8>),
    /// Start (or change) streaming.
    Start(Stream),
    /// Stop streaming.
    Stop,
}

/// The server's answer to one command line from a client (`peer` for UDP streaming to
/// its own address); `version` is the session's protocol version, which `Version` sets.
/// Pure but for reading `state`: every input gives an answer, never a panic.
pub fn handle_command(line: &str, version: &mut String, state: &LiveState, peer: Option<SocketAddr>) -> Effect {
    let words: Vec<String> = line.split_whitespace().map(str::to_ascii_lowercase).collect();
    Effect::Reply(match words.first().map(String::as_str) {
        Some("version") => match words.get(1) {
            Some(v) if supported_version(v) => {
                version.clone_from(v);
                text(COMMAND, &format!("Version set to {v}"))
            }
            _ => text(ERROR, "Version NOT supported"),
        },
        Some("qtmversion") => text(COMMAND, concat!("QTM Version is primas ", env!("CARGO_PKG_VERSION"))),
        Some("byteorder") => text(COMMAND, "Byte order is little endian"),
        Some("getstate") => packet(EVENT, &[1]),
        Some("getparameters") => text(XML, &parameters_xml(state, version, &words[1..])),
        Some("streamframes") if words.get(1).map(String::as_str) == Some("stop") => return Effect::Stop,
        Some("streamframes") => match parse_stream(&words[1..], peer, state.rate_hz()) {
            Ok(s) => return Effect::Start(s),
            Err(e) => text(ERROR, &e),
        },
        Some("getcurrentframe") => {
            let components: Option<Vec<Component>> = words[1..].iter().map(|w| Component::parse(w)).collect();
            match components {
                Some(c) if !c.is_empty() => {
                    let latest = state.latest.lock().unwrap_or_else(std::sync::PoisonError::into_inner).clone();
                    latest.map_or_else(
                        || packet(NO_MORE_DATA, &[]),
                        |f| {
                            let labels = state.labels.lock().unwrap_or_else(std::sync::PoisonError::into_inner).len();
                            data_packet(&f, &c, labels)
                        },
                    )
                }
                _ => text(ERROR, "Parse error"),
            }
        }
        Some(
            "takecontrol" | "releasecontrol" | "new" | "close" | "start" | "stop" | "load" | "save" | "loadproject"
            | "trig" | "setqtmevent" | "calibrate" | "led" | "getcapturec3d" | "getcaptureqtm",
        ) => text(ERROR, "Command not supported"),
        _ => text(ERROR, "Parse error"),
    })
}

fn supported_version(v: &str) -> bool {
    let Some((major, minor)) = v.split_once('.') else { return false };
    major == "1" && minor.parse::<u32>().is_ok_and(|m| (1..=25).contains(&m))
}

fn parse_stream(words: &[String], peer: Option<SocketAddr>, rate_hz: f64) -> std::result::Result<Stream, String> {
    let mut s = Stream { divisor: 1, ..Stream::default() };
    let mut rest = words.iter();
    match rest.next().map(String::as_str) {
        Some("allframes") => {}
        Some(w) if w.starts_with("frequencydivisor:") => {
            s.divisor = w["frequencydivisor:".len()..].parse().map_err(|_| "Parse error".to_string())?;
        }
        Some(w) if w.starts_with("frequency:") => {
            // Frequency:n is served as the nearest divisor of the frame rate.
            let f: f64 = w["frequency:".len()..].parse().map_err(|_| "Parse error".to_string())?;
            if !(f.is_finite() && f > 0.0) {
                return Err("Parse error".into());
            }
            s.divisor = (rate_hz / f).round().max(1.0) as u32;
        }
        _ => return Err("Parse error".into()),
    }
    for w in rest {
        if let Some(port) = w.strip_prefix("udp:") {
            let (host, port) = match port.rsplit_once(':') {
                Some((h, p)) => (h.parse().ok(), p),
                None => (peer.map(|p| p.ip()), port),
            };
            let port: u16 = port.parse().map_err(|_| "Parse error".to_string())?;
            let ip = host.ok_or_else(|| "Parse error".to_string())?;
            s.udp = Some(SocketAddr::new(ip, port));
        } else {
            let c = Component::parse(w).ok_or_else(|| format!("Unsupported component: {w}"))?;
            s.components.push(c);
        }
    }
    if s.components.is_empty() {
        return Err("Parse error".into());
    }
    Ok(s)
}
