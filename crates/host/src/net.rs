//! The virtual box's end of a network link (`simulate --tcp/--udp`): the same wire
//! packets as on the serial line, as the COBS byte stream over TCP or one datagram per
//! camera packet over UDP. The host's end is [`crate::record::BoxLink`].

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError, mpsc};
use std::time::Duration;

use anyhow::{Context, Result};

/// Which network transport.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Transport {
    Tcp,
    Udp,
}

/// The host the box sends to: the TCP connection it accepted, or the UDP address its
/// commands came from (the box answers whoever spoke last, as a camera on a network does).
enum Peer {
    Tcp(Option<TcpStream>),
    Udp(Option<SocketAddr>),
}

/// The box's network end: a listening socket, the host once it has spoken, and a thread
/// reading the host's commands.
#[derive(Debug)]
pub struct NetEnd {
    udp: Option<UdpSocket>,
    peer: Arc<Mutex<Peer>>,
    stop: Arc<AtomicBool>,
    reader: Option<std::thread::JoinHandle<()>>,
}

impl std::fmt::Debug for Peer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Peer::Tcp(s) => write!(f, "Tcp({:?})", s.as_ref().and_then(|s| s.peer_addr().ok())),
            Peer::Udp(a) => write!(f, "Udp({a:?})"),
        }
    }
}

impl NetEnd {
    /// Listens on `address` (`host:port`; port 0 picks one); returns the end, the host's
    /// commands as they arrive, and the address to give the host (`tcp://…` or `udp://…`).
    pub fn open(transport: Transport, address: &str) -> Result<(Self, mpsc::Receiver<Vec<u8>>, String)> {
        let (tx, commands) = mpsc::channel::<Vec<u8>>();
        let stop = Arc::new(AtomicBool::new(false));
        let stop_reader = stop.clone();
        match transport {
            Transport::Tcp => {
                let listener =
                    TcpListener::bind(address).with_context(|| format!("listening for the host on tcp://{address}"))?;
                let local = listener.local_addr()?;
                listener.set_nonblocking(true)?;
                let peer = Arc::new(Mutex::new(Peer::Tcp(None)));
                let writer = peer.clone();
                let reader = std::thread::spawn(move || serve_tcp(&listener, &writer, &tx, &stop_reader));
                let end = NetEnd { udp: None, peer, stop, reader: Some(reader) };
                Ok((end, commands, format!("tcp://{local}")))
            }
            Transport::Udp => {
                let socket =
                    UdpSocket::bind(address).with_context(|| format!("listening for the host on udp://{address}"))?;
                let local = socket.local_addr()?;
                socket.set_read_timeout(Some(Duration::from_millis(20)))?;
                let _ = socket2::SockRef::from(&socket).set_send_buffer_size(4 << 20);
                let input = socket.try_clone()?;
                let peer = Arc::new(Mutex::new(Peer::Udp(None)));
                let writer = peer.clone();
                let reader = std::thread::spawn(move || {
                    let mut buf = [0u8; 512];
                    while !stop_reader.load(Ordering::Relaxed) {
                        if let Ok((n, from)) = input.recv_from(&mut buf) {
                            *writer.lock().unwrap_or_else(PoisonError::into_inner) = Peer::Udp(Some(from));
                            if n > 0 && tx.send(buf[..n].to_vec()).is_err() {
                                return;
                            }
                        }
                    }
                });
                let end = NetEnd { udp: Some(socket), peer, stop, reader: Some(reader) };
                Ok((end, commands, format!("udp://{local}")))
            }
        }
    }

    /// Sends `bytes` (whole COBS frames) to the host, if one is there: over TCP as they
    /// are (blocking while the host is slow to read: a fast box runs at the host's pace),
    /// over UDP one datagram per frame. Nothing is sent before the host has spoken.
    pub fn send(&mut self, bytes: &[u8]) {
        let mut peer = self.peer.lock().unwrap_or_else(PoisonError::into_inner);
        match &mut *peer {
            Peer::Tcp(stream) => {
                if let Some(s) = stream.as_mut()
                    && s.write_all(bytes).is_err()
                {
                    // The host has gone; a new one may connect.
                    *stream = None;
                }
            }
            Peer::Udp(Some(to)) => {
                let Some(socket) = self.udp.as_ref() else { return };
                // A datagram the network refuses is lost: the box, like a camera, does not wait.
                for packet in bytes.split_inclusive(|&b| b == 0) {
                    let _ = socket.send_to(packet, *to);
                }
            }
            Peer::Udp(None) => {}
        }
    }
}

/// Accepts one host at a time and forwards its commands; a host that closes its connection
/// can be followed by another (the recorder's `--reconnect`).
fn serve_tcp(listener: &TcpListener, peer: &Mutex<Peer>, tx: &mpsc::Sender<Vec<u8>>, stop: &AtomicBool) {
    let mut buf = [0u8; 512];
    while !stop.load(Ordering::Relaxed) {
        let Ok((stream, _)) = listener.accept() else {
            std::thread::sleep(Duration::from_millis(10));
            continue;
        };
        let Ok(mut input) = stream.try_clone() else { continue };
        let _ = stream.set_nonblocking(false);
        let _ = stream.set_nodelay(true);
        let _ = input.set_read_timeout(Some(Duration::from_millis(20)));
        *peer.lock().unwrap_or_else(PoisonError::into_inner) = Peer::Tcp(Some(stream));
        while !stop.load(Ordering::Relaxed) {
            match input.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => {
                    if tx.send(buf[..n].to_vec()).is_err() {
                        return;
                    }
                }
                Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(_) => break,
            }
        }
        *peer.lock().unwrap_or_else(PoisonError::into_inner) = Peer::Tcp(None);
    }
}

impl Drop for NetEnd {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(reader) = self.reader.take() {
            let _ = reader.join();
        }
    }
}
