//! `record --live --foxglove ADDR`: the live data as Foxglove messages over Foxglove's
//! WebSocket protocol (the `foxglove` crate's server; cargo feature `foxglove-ws`), so a user
//! opens Foxglove, connects to `ws://ADDR` and watches markers, cameras and 2D centres as
//! they come. Topics as in the log: `/markers` (`SceneUpdate`), `/camera<c>/centres`
//! (`ImageAnnotations`), `/camera<c>/calibration` (`CameraCalibration`), `/tf`
//! (`FrameTransforms`; cameras and calibrations are repeated once a second for clients that
//! join late). The SDK keeps a bounded backlog per client and drops for slow ones.

use std::sync::Arc;

use anyhow::{Result, anyhow};
use foxglove::messages::{
    CameraCalibration, Color, FrameTransform, FrameTransforms, ImageAnnotations, Point2, PointsAnnotation, Pose,
    Quaternion, SceneEntity, SceneUpdate, SpherePrimitive, TextPrimitive, Timestamp, Vector3,
};
use primas_calib::Camera;

use crate::live::LiveFrame;

/// The running server and its channels.
pub struct FoxgloveLive {
    // Kept alive: dropping the context disconnects the channels.
    _context: Arc<foxglove::Context>,
    handle: Option<foxglove::WebSocketServerHandle>,
    markers: foxglove::Channel<SceneUpdate>,
    centres: Vec<foxglove::Channel<ImageAnnotations>>,
    calibrations: Vec<foxglove::Channel<CameraCalibration>>,
    transforms: foxglove::Channel<FrameTransforms>,
    cameras: Vec<Camera>,
    last_static_us: Option<u64>,
}

impl std::fmt::Debug for FoxgloveLive {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FoxgloveLive").field("port", &self.port()).finish_non_exhaustive()
    }
}

fn time(us: u64) -> Timestamp {
    Timestamp::new((us / 1_000_000) as u32, (us % 1_000_000) as u32 * 1000)
}

fn rgba(r: f64, g: f64, b: f64) -> Color {
    Color { r, g, b, a: 1.0 }
}

impl FoxgloveLive {
    /// Starts the WebSocket server on `address` (host:port; port 0 picks one).
    pub fn start(address: std::net::SocketAddr, cameras: Vec<Camera>) -> Result<Self> {
        let context = foxglove::Context::new();
        let handle = foxglove::WebSocketServer::new()
            .name("primas")
            .context(&context)
            .bind(address.ip().to_string(), address.port())
            .start_blocking()
            .map_err(|e| anyhow!("starting the Foxglove WebSocket server on {address}: {e}"))?;
        let markers = context.channel_builder("/markers").build();
        let transforms = context.channel_builder(crate::log::TOPIC_TRANSFORMS).build();
        let centres =
            (0..cameras.len()).map(|c| context.channel_builder(crate::log::annotations_topic(c)).build()).collect();
        let calibrations =
            (0..cameras.len()).map(|c| context.channel_builder(crate::log::calibration_topic(c)).build()).collect();
        Ok(FoxgloveLive {
            _context: context,
            handle: Some(handle),
            markers,
            centres,
            calibrations,
            transforms,
            cameras,
            last_static_us: None,
        })
    }

    /// The port the server listens on.
    pub fn port(&self) -> u16 {
        self.handle.as_ref().map_or(0, foxglove::WebSocketServerHandle::port)
    }

    /// Publishes one live frame (and, once a second, the cameras).
    pub fn publish(&mut self, frame: &LiveFrame) {
        let t = time(frame.timestamp_us);
        if self.last_static_us.is_none_or(|last| frame.timestamp_us >= last + 1_000_000) {
            self.last_static_us = Some(frame.timestamp_us);
            self.publish_cameras(t);
        }
        let pose = |p: [f64; 3]| {
            Some(Pose {
                position: Some(Vector3 { x: p[0], y: p[1], z: p[2] }),
                orientation: Some(Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }),
            })
        };
        let entity = SceneEntity {
            timestamp: Some(t),
            frame_id: "world".into(),
            id: "markers".into(),
            spheres: frame
                .points
                .iter()
                .map(|(_, m)| SpherePrimitive {
                    pose: pose(m.position),
                    size: Some(Vector3 { x: 0.02, y: 0.02, z: 0.02 }),
                    color: Some(rgba(0.1, 0.8, 0.2)),
                })
                .collect(),
            texts: frame
                .points
                .iter()
                .map(|(_, m)| TextPrimitive {
                    pose: pose([m.position[0], m.position[1], m.position[2] + 0.03]),
                    billboard: true,
                    font_size: 12.0,
                    scale_invariant: true,
                    color: Some(rgba(1.0, 1.0, 1.0)),
                    text: m.label.clone().unwrap_or_else(|| m.track.to_string()),
                })
                .collect(),
            ..SceneEntity::default()
        };
        self.markers.log(&SceneUpdate { deletions: Vec::new(), entities: vec![entity] });
        for (c, channel) in self.centres.iter().enumerate() {
            let points: Vec<Point2> = frame
                .centres
                .get(c)
                .and_then(Option::as_ref)
                .map(|cc| cc.markers.iter().map(|m| Point2 { x: m.0, y: m.1 }).collect())
                .unwrap_or_default();
            channel.log(&ImageAnnotations {
                timestamp: Some(t),
                points: vec![PointsAnnotation {
                    timestamp: Some(t),
                    r#type: 1, // POINTS
                    points,
                    outline_color: Some(rgba(0.1, 1.0, 0.2)),
                    fill_color: Some(rgba(0.1, 1.0, 0.2)),
                    thickness: 4.0,
                    ..PointsAnnotation::default()
                }],
                ..ImageAnnotations::default()
            });
        }
    }

    fn publish_cameras(&self, t: Timestamp) {
        let transforms = self
            .cameras
            .iter()
            .enumerate()
            .map(|(c, cam)| {
                let centre = cam.exterior.centre();
                let q = nalgebra::UnitQuaternion::from_rotation_matrix(&cam.exterior.rotation.inverse());
                FrameTransform {
                    timestamp: Some(t),
                    parent_frame_id: "world".into(),
                    child_frame_id: format!("camera{c}"),
                    translation: Some(Vector3 { x: centre.x, y: centre.y, z: centre.z }),
                    rotation: Some(Quaternion { x: q.i, y: q.j, z: q.k, w: q.w }),
                }
            })
            .collect();
        self.transforms.log(&FrameTransforms { transforms });
        for (c, (cam, channel)) in self.cameras.iter().zip(&self.calibrations).enumerate() {
            let i = &cam.interior;
            let (k, p) = crate::log::calibration_k_and_p(i);
            channel.log(&CameraCalibration {
                timestamp: Some(t),
                frame_id: format!("camera{c}"),
                width: cam.width,
                height: cam.height,
                distortion_model: crate::log::foxglove_distortion_model(&i.distortion).into(),
                d: i.distortion.to_opencv(),
                k: k.to_vec(),
                r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                p: p.to_vec(),
            });
        }
    }
}

impl Drop for FoxgloveLive {
    fn drop(&mut self) {
        if let Some(h) = self.handle.take() {
            let _ = h.stop();
        }
    }
}
