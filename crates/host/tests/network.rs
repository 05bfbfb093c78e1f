//! The box over the network: the virtual box serving TCP and UDP on loopback, `record`
//! connecting to it, and every packet the box sent, lost or corrupted accounted for.

use std::path::PathBuf;
use std::time::Duration;

use primas_host::net::Transport;
use primas_host::record::{BoxLink, RecordOptions, RecordSummary, record_link};
use primas_host::vbox::{
    BoxOutput, LinkFaults, LinkReport, SceneKind, SimSettings, Truth, VirtualBox, run_on_link_with,
};

#[path = "support/scratch.rs"]
mod scratch;

/// `name` in this process's scratch folder.
fn temp(name: &str) -> PathBuf {
    scratch::process_folder("primas-net").join(name)
}

/// Runs a walk of `frames` on a box serving `transport` with `faults`, records it, and
/// returns what the recorder counted and what the box did.
fn over(transport: Transport, frames: usize, fast: bool, faults: LinkFaults) -> (RecordSummary, LinkReport) {
    let truth = Truth::new(SimSettings { scene: SceneKind::Walk, frames, ..SimSettings::default() }).unwrap();
    let output = BoxOutput::Net { transport, address: "127.0.0.1:0".into() };
    let (tx, rx) = std::sync::mpsc::channel();
    let boxed = std::thread::spawn(move || {
        run_on_link_with(VirtualBox::new(truth), &output, fast, true, Duration::from_secs(3), &faults, |p| {
            tx.send(p.to_string()).unwrap();
        })
        .unwrap()
    });
    let path = rx.recv().unwrap();
    let link = match path.split_once("://") {
        Some(("tcp", a)) => BoxLink::Tcp(a.to_string()),
        Some(("udp", a)) => BoxLink::Udp(a.to_string()),
        _ => panic!("the box's address {path}"),
    };
    let out = temp(&format!("{transport:?}-{frames}.mcap"));
    let options = RecordOptions { frames: Some(frames as u64), ..RecordOptions::default() };
    let summary = record_link(&link, &out, &options).unwrap();
    let sent = boxed.join().unwrap();
    eprintln!("{}\nbox: {sent:?}", summary.describe());
    (summary, sent)
}

#[test]
fn tcp_carries_the_byte_stream_whole() {
    let faults = LinkFaults { corrupt_every: Some(40), burst_packets: 2, seed: 3, ..LinkFaults::default() };
    let (summary, sent) = over(Transport::Tcp, 300, true, faults);
    let s = summary.status;
    assert_eq!(s.frames, 300);
    assert!(sent.packets_corrupted > 0);
    assert_eq!(s.rejected_fragments, sent.packets_corrupted, "each corrupted packet one rejected run");
    assert_eq!(s.missing_packets, sent.packets_corrupted);
    assert_eq!(s.packets, sent.packets_sent - sent.packets_corrupted);
}

#[test]
fn udp_datagrams_lost_and_corrupted_are_counted_exactly() {
    // Paced at the box's 100 Hz, as a camera on a network sends (UDP has no back-pressure).
    let faults = LinkFaults {
        corrupt_every: Some(50),
        burst_packets: 2,
        lose_every: Some(60),
        seed: 11,
        ..LinkFaults::default()
    };
    let (summary, sent) = over(Transport::Udp, 200, false, faults);
    let s = summary.status;
    assert_eq!(s.frames, 200);
    assert!(sent.packets_lost > 0 && sent.packets_corrupted > 0, "{sent:?}");
    assert_eq!(s.rejected_fragments, sent.packets_corrupted);
    assert_eq!(s.missing_packets, sent.packets_lost + sent.packets_corrupted, "lost datagrams are missing packets");
    assert_eq!(s.packets, sent.packets_sent - sent.packets_lost - sent.packets_corrupted);
}

#[test]
fn udp_datagrams_overtaken_are_put_back_in_their_frame() {
    let faults = LinkFaults { reorder_every: Some(8), lose_every: Some(90), seed: 5, ..LinkFaults::default() };
    let (summary, sent) = over(Transport::Udp, 200, false, faults);
    let s = summary.status;
    assert!(sent.packets_reordered > 5, "{sent:?}");
    assert_eq!(s.frames, 200);
    assert_eq!(s.late_packets, 0, "a packet one frame late is within the assembler's window");
    assert_eq!(s.missing_packets, sent.packets_lost);
    assert_eq!(s.packets, sent.packets_sent - sent.packets_lost);
}
