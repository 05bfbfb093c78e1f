//! The binary forms of `/primas/centres` (`record --log-format protobuf`) and of a track
//! file's `/primas/points` (`reconstruct --log-format protobuf`): protobuf, which
//! Foxglove decodes natively from the schema stored in the file (a `FileDescriptorSet`),
//! as it does ROS 2 and its own schemas. Protobuf rather than flatbuffers: MCAP readers in
//! every language take it without generated code, and a frame's markers go in packed arrays
//! (x, y, area, flags), about 20 bytes a marker instead of JSON's 40 and with no text
//! formatting of numbers, the recorder's main cost.

use prost::Message;
use prost_types::field_descriptor_proto::{Label, Type};
use prost_types::{DescriptorProto, FieldDescriptorProto, FileDescriptorProto, FileDescriptorSet};

use super::{CameraCentres, Centre, CentresFrame, PointsFrame, TrackedMarker, marker_look as look};

/// The schema's name in the file (the message's full protobuf name).
pub const CENTRES_MESSAGE: &str = "primas.CentresFrame";

/// One frame's centres, all cameras.
#[derive(Clone, PartialEq, Message)]
pub struct CentresFrameProto {
    #[prost(uint32, tag = "1")]
    pub frame: u32,
    #[prost(uint64, tag = "2")]
    pub timestamp_us: u64,
    /// Cameras of the rig: entries of `cameras` name theirs; the rest are missing packets.
    #[prost(uint32, tag = "3")]
    pub camera_count: u32,
    #[prost(message, repeated, tag = "4")]
    pub cameras: Vec<CameraCentresProto>,
}

/// One camera's packet: its markers as parallel packed arrays.
#[derive(Clone, PartialEq, Message)]
pub struct CameraCentresProto {
    #[prost(uint32, tag = "1")]
    pub camera: u32,
    #[prost(uint32, tag = "2")]
    pub status: u32,
    #[prost(double, repeated, tag = "3")]
    pub x: Vec<f64>,
    #[prost(double, repeated, tag = "4")]
    pub y: Vec<f64>,
    #[prost(uint32, repeated, tag = "5")]
    pub area: Vec<u32>,
    #[prost(uint32, repeated, tag = "6")]
    pub flags: Vec<u32>,
}

impl CentresFrameProto {
    /// Fills `self` from `frame`, reusing its arrays (the recorder keeps one: no allocation
    /// per frame once the largest frame has been seen).
    pub fn fill(&mut self, frame: &CentresFrame) {
        self.frame = frame.frame;
        self.timestamp_us = frame.timestamp_us;
        self.camera_count = frame.cameras.len() as u32;
        let present = frame.cameras.iter().filter(|c| c.is_some()).count();
        self.cameras.resize_with(present, CameraCentresProto::default);
        for (slot, (c, cam)) in
            self.cameras.iter_mut().zip(frame.cameras.iter().enumerate().filter_map(|(c, o)| Some((c, o.as_ref()?))))
        {
            slot.camera = c as u32;
            slot.status = u32::from(cam.status);
            slot.x.clear();
            slot.y.clear();
            slot.area.clear();
            slot.flags.clear();
            for m in &cam.markers {
                slot.x.push(m.0);
                slot.y.push(m.1);
                slot.area.push(u32::from(m.2));
                slot.flags.push(u32::from(m.3));
            }
        }
    }

    /// The frame this encodes; an error names what is inconsistent.
    pub fn to_frame(&self) -> Result<CentresFrame, String> {
        let count = self.camera_count as usize;
        if count > 4096 {
            return Err(format!("camera_count {count} is beyond any rig"));
        }
        let mut cameras: Vec<Option<CameraCentres>> = vec![None; count];
        for cam in &self.cameras {
            let c = cam.camera as usize;
            let n = cam.x.len();
            if cam.y.len() != n || cam.area.len() != n || cam.flags.len() != n {
                return Err(format!(
                    "camera {c}: x, y, area and flags differ in length ({n}, {}, {}, {})",
                    cam.y.len(),
                    cam.area.len(),
                    cam.flags.len()
                ));
            }
            let slot = cameras.get_mut(c).ok_or_else(|| format!("camera {c} of a rig of {count}"))?;
            if slot.is_some() {
                return Err(format!("camera {c} twice"));
            }
            let small = |v: u32, what: &str, max: u32| {
                if v <= max { Ok(v) } else { Err(format!("camera {c}: {what} {v} is over {max}")) }
            };
            let status = small(cam.status, "status", u32::from(u8::MAX))? as u8;
            let markers = (0..n)
                .map(|k| {
                    let area = small(cam.area[k], "area", u32::from(u16::MAX))? as u16;
                    let flags = small(cam.flags[k], "flags", u32::from(u8::MAX))? as u8;
                    Ok(Centre(cam.x[k], cam.y[k], area, flags))
                })
                .collect::<Result<Vec<_>, String>>()?;
            *slot = Some(CameraCentres { status, markers });
        }
        Ok(CentresFrame { frame: self.frame, timestamp_us: self.timestamp_us, cameras })
    }
}

/// The schema's name of a track file's points in protobuf form.
pub const POINTS_MESSAGE: &str = "primas.PointsFrame";

/// One frame's 3D points as parallel packed arrays (point k is element k of each; its views,
/// for particles, `view_counts[k]` `[camera, index]` pairs in `views`, in order).
#[derive(Clone, PartialEq, Message)]
pub struct PointsFrameProto {
    #[prost(uint32, tag = "1")]
    pub frame: u32,
    #[prost(uint64, tag = "2")]
    pub timestamp_us: u64,
    #[prost(uint64, repeated, tag = "3")]
    pub track: Vec<u64>,
    #[prost(double, repeated, tag = "4")]
    pub x: Vec<f64>,
    #[prost(double, repeated, tag = "5")]
    pub y: Vec<f64>,
    #[prost(double, repeated, tag = "6")]
    pub z: Vec<f64>,
    #[prost(double, repeated, tag = "7")]
    pub rms_px: Vec<f64>,
    #[prost(uint32, repeated, tag = "8")]
    pub cameras: Vec<u32>,
    /// Empty, or one name a point ("" for none).
    #[prost(string, repeated, tag = "9")]
    pub label: Vec<String>,
    /// Empty, or one count a point.
    #[prost(uint32, repeated, tag = "10")]
    pub view_counts: Vec<u32>,
    #[prost(uint32, repeated, tag = "11")]
    pub views: Vec<u32>,
}

impl PointsFrameProto {
    /// Fills `self` from `frame`, reusing its arrays.
    pub fn fill(&mut self, frame: &PointsFrame) {
        self.frame = frame.frame;
        self.timestamp_us = frame.timestamp_us;
        let points = &frame.points;
        self.track.clear();
        self.track.extend(points.iter().map(|p| p.track));
        for (axis, column) in [&mut self.x, &mut self.y, &mut self.z].into_iter().enumerate() {
            column.clear();
            column.extend(points.iter().map(|p| p.position[axis]));
        }
        self.rms_px.clear();
        self.rms_px.extend(points.iter().map(|p| p.rms_px));
        self.cameras.clear();
        self.cameras.extend(points.iter().map(|p| u32::try_from(p.cameras).unwrap_or(u32::MAX)));
        self.label.clear();
        if points.iter().any(|p| p.label.is_some()) {
            self.label.extend(points.iter().map(|p| p.label.clone().unwrap_or_default()));
        }
        self.view_counts.clear();
        self.views.clear();
        if points.iter().any(|p| !p.views.is_empty()) {
            for p in points {
                self.view_counts.push(u32::try_from(p.views.len()).unwrap_or(u32::MAX));
                self.views.extend(p.views.iter().flatten());
            }
        }
    }

    /// The frame this encodes; an error names what is inconsistent.
    pub fn to_frame(&self) -> Result<PointsFrame, String> {
        let n = self.track.len();
        for (name, len) in [
            ("x", self.x.len()),
            ("y", self.y.len()),
            ("z", self.z.len()),
            ("rms_px", self.rms_px.len()),
            ("cameras", self.cameras.len()),
        ] {
            if len != n {
                return Err(format!("{name} has {len} values for {n} tracks"));
            }
        }
        for (name, len) in [("label", self.label.len()), ("view_counts", self.view_counts.len())] {
            if len != 0 && len != n {
                return Err(format!("{name} has {len} values for {n} points (none or one a point)"));
            }
        }
        let pairs: u64 = self.view_counts.iter().map(|&c| u64::from(c)).sum();
        if pairs * 2 != self.views.len() as u64 {
            return Err(format!("view_counts give {pairs} views, views holds {} numbers", self.views.len()));
        }
        let mut at = 0;
        let points = (0..n)
            .map(|k| {
                let count = self.view_counts.get(k).map_or(0, |&c| c as usize);
                let views = self.views[at..at + 2 * count].chunks_exact(2).map(|v| [v[0], v[1]]).collect();
                at += 2 * count;
                TrackedMarker {
                    track: self.track[k],
                    position: [self.x[k], self.y[k], self.z[k]],
                    rms_px: self.rms_px[k],
                    cameras: self.cameras[k] as usize,
                    label: self.label.get(k).filter(|l| !l.is_empty()).cloned(),
                    views,
                }
            })
            .collect();
        Ok(PointsFrame { frame: self.frame, timestamp_us: self.timestamp_us, points })
    }
}

/// The `FileDescriptorSet` of [`PointsFrameProto`].
pub fn points_descriptor() -> Vec<u8> {
    let repeated = |name: &str, number: i32, ty: Type| field(name, number, ty, true, None);
    let frame = DescriptorProto {
        name: Some("PointsFrame".into()),
        field: vec![
            field("frame", 1, Type::Uint32, false, None),
            field("timestamp_us", 2, Type::Uint64, false, None),
            repeated("track", 3, Type::Uint64),
            repeated("x", 4, Type::Double),
            repeated("y", 5, Type::Double),
            repeated("z", 6, Type::Double),
            repeated("rms_px", 7, Type::Double),
            repeated("cameras", 8, Type::Uint32),
            repeated("label", 9, Type::String),
            repeated("view_counts", 10, Type::Uint32),
            repeated("views", 11, Type::Uint32),
        ],
        ..DescriptorProto::default()
    };
    primas_file("points", vec![frame])
}

/// The schema's name of a track file's spheres in protobuf form.
pub const SCENE_MESSAGE: &str = "foxglove.SceneUpdate";

/// Foxglove's `SceneUpdate` with one entity of spheres and texts, as far as primas writes it
/// (field numbers as in Foxglove's schemas: its 3D panel and `foxglove_schemas_protobuf`
/// read the messages as their own).
#[derive(Clone, PartialEq, Message)]
pub struct SceneUpdateProto {
    #[prost(message, repeated, tag = "2")]
    pub entities: Vec<SceneEntityProto>,
}

/// Foxglove's `SceneEntity`.
#[derive(Clone, PartialEq, Message)]
pub struct SceneEntityProto {
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<prost_types::Timestamp>,
    #[prost(string, tag = "2")]
    pub frame_id: String,
    #[prost(string, tag = "3")]
    pub id: String,
    /// Zero: until replaced.
    #[prost(message, optional, tag = "4")]
    pub lifetime: Option<prost_types::Duration>,
    #[prost(message, repeated, tag = "9")]
    pub spheres: Vec<SphereProto>,
    #[prost(message, repeated, tag = "13")]
    pub texts: Vec<TextProto>,
}

/// Foxglove's `SpherePrimitive`.
#[derive(Clone, PartialEq, Message)]
pub struct SphereProto {
    #[prost(message, optional, tag = "1")]
    pub pose: Option<PoseProto>,
    #[prost(message, optional, tag = "2")]
    pub size: Option<Vector3Proto>,
    #[prost(message, optional, tag = "3")]
    pub color: Option<ColourProto>,
}

/// Foxglove's `TextPrimitive`.
#[derive(Clone, PartialEq, Message)]
pub struct TextProto {
    #[prost(message, optional, tag = "1")]
    pub pose: Option<PoseProto>,
    #[prost(bool, tag = "2")]
    pub billboard: bool,
    #[prost(double, tag = "3")]
    pub font_size: f64,
    #[prost(bool, tag = "4")]
    pub scale_invariant: bool,
    #[prost(message, optional, tag = "5")]
    pub color: Option<ColourProto>,
    #[prost(string, tag = "6")]
    pub text: String,
}

/// Foxglove's `Pose`.
#[derive(Clone, Copy, PartialEq, Message)]
pub struct PoseProto {
    #[prost(message, optional, tag = "1")]
    pub position: Option<Vector3Proto>,
    #[prost(message, optional, tag = "2")]
    pub orientation: Option<QuaternionProto>,
}

/// Foxglove's `Vector3`.
#[derive(Clone, Copy, PartialEq, Message)]
pub struct Vector3Proto {
    #[prost(double, tag = "1")]
    pub x: f64,
    #[prost(double, tag = "2")]
    pub y: f64,
    #[prost(double, tag = "3")]
    pub z: f64,
}

/// Foxglove's `Quaternion`.
#[derive(Clone, Copy, PartialEq, Message)]
pub struct QuaternionProto {
    #[prost(double, tag = "1")]
    pub x: f64,
    #[prost(double, tag = "2")]
    pub y: f64,
    #[prost(double, tag = "3")]
    pub z: f64,
    #[prost(double, tag = "4")]
    pub w: f64,
}

impl SceneUpdateProto {
    /// Fills `self` with `markers` as 2 cm spheres labelled by name or track, at
    /// `timestamp_us`: what the JSON `scene_update` of the track files draws.
    pub fn fill(&mut self, markers: &[TrackedMarker], timestamp_us: u64) {
        let pose = |[x, y, z]: [f64; 3]| {
            Some(PoseProto {
                position: Some(Vector3Proto { x, y, z }),
                orientation: Some(QuaternionProto { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }),
            })
        };
        self.entities.resize_with(1, SceneEntityProto::default);
        let e = &mut self.entities[0];
        e.timestamp = Some(timestamp(timestamp_us));
        "world".clone_into(&mut e.frame_id);
        "markers".clone_into(&mut e.id);
        e.lifetime = Some(prost_types::Duration { seconds: 0, nanos: 0 });
        let colour = |[r, g, b, a]: [f64; 4]| Some(ColourProto { r, g, b, a });
        let d = look::SPHERE_M;
        e.spheres.clear();
        e.spheres.extend(markers.iter().map(|m| SphereProto {
            pose: pose(m.position),
            size: Some(Vector3Proto { x: d, y: d, z: d }),
            color: colour(look::SPHERE_RGBA),
        }));
        e.texts.clear();
        e.texts.extend(markers.iter().map(|m| {
            let mut p = m.position;
            p[2] += look::LABEL_ABOVE_M;
            TextProto {
                pose: pose(p),
                billboard: true,
                font_size: look::LABEL_FONT,
                scale_invariant: true,
                color: colour(look::LABEL_RGBA),
                text: m.caption().into_owned(),
            }
        }));
    }
}

/// The `FileDescriptorSet` of [`SceneUpdateProto`]: Foxglove's messages as far as primas
/// writes them, and `google.protobuf`'s `Timestamp` and `Duration`.
pub fn scene_descriptor() -> Vec<u8> {
    let double = |name: &str, number: i32| field(name, number, Type::Double, false, None);
    let boolean = |name: &str, number: i32| field(name, number, Type::Bool, false, None);
    let string = |name: &str, number: i32| field(name, number, Type::String, false, None);
    let message =
        |name: &str, number: i32, ty: &str, repeated: bool| field(name, number, Type::Message, repeated, Some(ty));
    let described = |name: &str, field: Vec<FieldDescriptorProto>| DescriptorProto {
        name: Some(name.into()),
        field,
        ..DescriptorProto::default()
    };
    let foxglove = FileDescriptorProto {
        name: Some("foxglove/SceneUpdate.proto".into()),
        package: Some("foxglove".into()),
        dependency: vec!["google/protobuf/timestamp.proto".into(), "google/protobuf/duration.proto".into()],
        message_type: vec![
            described("SceneUpdate", vec![message("entities", 2, ".foxglove.SceneEntity", true)]),
            described(
                "SceneEntity",
                vec![
                    message("timestamp", 1, ".google.protobuf.Timestamp", false),
                    string("frame_id", 2),
                    string("id", 3),
                    message("lifetime", 4, ".google.protobuf.Duration", false),
                    message("spheres", 9, ".foxglove.SpherePrimitive", true),
                    message("texts", 13, ".foxglove.TextPrimitive", true),
                ],
            ),
            described(
                "SpherePrimitive",
                vec![
                    message("pose", 1, ".foxglove.Pose", false),
                    message("size", 2, ".foxglove.Vector3", false),
                    message("color", 3, ".foxglove.Color", false),
                ],
            ),
            described(
                "TextPrimitive",
                vec![
                    message("pose", 1, ".foxglove.Pose", false),
                    boolean("billboard", 2),
                    double("font_size", 3),
                    boolean("scale_invariant", 4),
                    message("color", 5, ".foxglove.Color", false),
                    string("text", 6),
                ],
            ),
            described(
                "Pose",
                vec![
                    message("position", 1, ".foxglove.Vector3", false),
                    message("orientation", 2, ".foxglove.Quaternion", false),
                ],
            ),
            described("Vector3", vec![double("x", 1), double("y", 2), double("z", 3)]),
            described("Quaternion", vec![double("x", 1), double("y", 2), double("z", 3), double("w", 4)]),
            colour_message(),
        ],
        syntax: Some("proto3".into()),
        ..FileDescriptorProto::default()
    };
    FileDescriptorSet {
        file: vec![google_time("timestamp", "Timestamp"), google_time("duration", "Duration"), foxglove],
    }
    .encode_to_vec()
}

/// A field of a message descriptor.
fn field(name: &str, number: i32, ty: Type, repeated: bool, type_name: Option<&str>) -> FieldDescriptorProto {
    FieldDescriptorProto {
        name: Some(name.into()),
        number: Some(number),
        label: Some(if repeated { Label::Repeated } else { Label::Optional } as i32),
        r#type: Some(ty as i32),
        type_name: type_name.map(Into::into),
        json_name: Some(name.into()),
        ..FieldDescriptorProto::default()
    }
}

/// A `FileDescriptorSet` of one file `primas/NAME.proto` in package `primas`.
fn primas_file(name: &str, messages: Vec<DescriptorProto>) -> Vec<u8> {
    let file = FileDescriptorProto {
        name: Some(format!("primas/{name}.proto")),
        package: Some("primas".into()),
        message_type: messages,
        syntax: Some("proto3".into()),
        ..FileDescriptorProto::default()
    };
    FileDescriptorSet { file: vec![file] }.encode_to_vec()
}

/// `google/protobuf/FILE.proto` with its message `NAME` of `seconds` and `nanos`
/// (`Timestamp`, `Duration`).
fn google_time(file: &str, name: &str) -> FileDescriptorProto {
    FileDescriptorProto {
        name: Some(format!("google/protobuf/{file}.proto")),
        package: Some("google.protobuf".into()),
        message_type: vec![DescriptorProto {
            name: Some(name.into()),
            field: vec![field("seconds", 1, Type::Int64, false, None), field("nanos", 2, Type::Int32, false, None)],
            ..DescriptorProto::default()
        }],
        syntax: Some("proto3".into()),
        ..FileDescriptorProto::default()
    }
}

/// Foxglove's `Color` message (`r g b a`, 0–1).
fn colour_message() -> DescriptorProto {
    let double = |name: &str, number: i32| field(name, number, Type::Double, false, None);
    DescriptorProto {
        name: Some("Color".into()),
        field: vec![double("r", 1), double("g", 2), double("b", 3), double("a", 4)],
        ..DescriptorProto::default()
    }
}

/// A time in µs as `google.protobuf.Timestamp`.
fn timestamp(us: u64) -> prost_types::Timestamp {
    prost_types::Timestamp { seconds: (us / 1_000_000) as i64, nanos: (us % 1_000_000) as i32 * 1000 }
}

/// The `FileDescriptorSet` stored as the schema: what Foxglove and any protobuf reader
/// decode the messages with.
pub fn centres_descriptor() -> Vec<u8> {
    let camera = DescriptorProto {
        name: Some("CameraCentres".into()),
        field: vec![
            field("camera", 1, Type::Uint32, false, None),
            field("status", 2, Type::Uint32, false, None),
            field("x", 3, Type::Double, true, None),
            field("y", 4, Type::Double, true, None),
            field("area", 5, Type::Uint32, true, None),
            field("flags", 6, Type::Uint32, true, None),
        ],
        ..DescriptorProto::default()
    };
    let frame = DescriptorProto {
        name: Some("CentresFrame".into()),
        field: vec![
            field("frame", 1, Type::Uint32, false, None),
            field("timestamp_us", 2, Type::Uint64, false, None),
            field("camera_count", 3, Type::Uint32, false, None),
            field("cameras", 4, Type::Message, true, Some(".primas.CameraCentres")),
        ],
        ..DescriptorProto::default()
    };
    primas_file("centres", vec![frame, camera])
}

/// The schema's name of the per-camera annotations in protobuf form.
pub const ANNOTATIONS_MESSAGE: &str = "foxglove.ImageAnnotations";

/// Foxglove's `ImageAnnotations` with only its `points` (field numbers as in Foxglove's
/// schemas, so its panels and `foxglove_schemas_protobuf` read the messages as their own).
#[derive(Clone, PartialEq, Message)]
pub struct ImageAnnotationsProto {
    #[prost(message, repeated, tag = "2")]
    pub points: Vec<PointsAnnotationProto>,
}

/// Foxglove's `PointsAnnotation`: the centres of one camera's packet as green points.
#[derive(Clone, PartialEq, Message)]
pub struct PointsAnnotationProto {
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<prost_types::Timestamp>,
    /// `PointsAnnotation.Type`: 1 = POINTS.
    #[prost(int32, tag = "2")]
    pub kind: i32,
    #[prost(message, repeated, tag = "3")]
    pub points: Vec<Point2Proto>,
    #[prost(message, optional, tag = "4")]
    pub outline_color: Option<ColourProto>,
    #[prost(message, optional, tag = "6")]
    pub fill_color: Option<ColourProto>,
    #[prost(double, tag = "7")]
    pub thickness: f64,
}

/// Foxglove's `Point2`.
#[derive(Clone, Copy, PartialEq, Message)]
pub struct Point2Proto {
    #[prost(double, tag = "1")]
    pub x: f64,
    #[prost(double, tag = "2")]
    pub y: f64,
}

/// Foxglove's `Color`.
#[derive(Clone, Copy, PartialEq, Message)]
pub struct ColourProto {
    #[prost(double, tag = "1")]
    pub r: f64,
    #[prost(double, tag = "2")]
    pub g: f64,
    #[prost(double, tag = "3")]
    pub b: f64,
    #[prost(double, tag = "4")]
    pub a: f64,
}

impl ImageAnnotationsProto {
    /// Fills `self` with the centres of `packets` at `timestamp_us`, reusing its arrays.
    pub fn fill(&mut self, packets: &[CameraCentres], timestamp_us: u64) {
        const GREEN: ColourProto = ColourProto { r: 0.1, g: 1.0, b: 0.2, a: 1.0 };
        self.points.resize_with(1, PointsAnnotationProto::default);
        let p = &mut self.points[0];
        p.timestamp = Some(timestamp(timestamp_us));
        p.kind = 1;
        p.points.clear();
        p.points.extend(packets.iter().flat_map(|c| &c.markers).map(|m| Point2Proto { x: m.0, y: m.1 }));
        p.outline_color = Some(GREEN);
        p.fill_color = Some(GREEN);
        p.thickness = 4.0;
    }
}

/// The `FileDescriptorSet` of [`ImageAnnotationsProto`]: Foxglove's messages as far as
/// primas writes them, and `google.protobuf.Timestamp`.
pub fn annotations_descriptor() -> Vec<u8> {
    let double = |name: &str, number: i32| field(name, number, Type::Double, false, None);
    let message =
        |name: &str, number: i32, ty: &str, repeated: bool| field(name, number, Type::Message, repeated, Some(ty));
    let points_type = prost_types::EnumDescriptorProto {
        name: Some("Type".into()),
        value: ["UNKNOWN", "POINTS", "LINE_LOOP", "LINE_STRIP", "LINE_LIST"]
            .iter()
            .zip(0..)
            .map(|(name, number)| prost_types::EnumValueDescriptorProto {
                name: Some((*name).into()),
                number: Some(number),
                ..Default::default()
            })
            .collect(),
        ..Default::default()
    };
    let foxglove = FileDescriptorProto {
        name: Some("foxglove/ImageAnnotations.proto".into()),
        package: Some("foxglove".into()),
        dependency: vec!["google/protobuf/timestamp.proto".into()],
        message_type: vec![
            DescriptorProto {
                name: Some("ImageAnnotations".into()),
                field: vec![message("points", 2, ".foxglove.PointsAnnotation", true)],
                ..DescriptorProto::default()
            },
            DescriptorProto {
                name: Some("PointsAnnotation".into()),
                field: vec![
                    message("timestamp", 1, ".google.protobuf.Timestamp", false),
                    FieldDescriptorProto {
                        type_name: Some(".foxglove.PointsAnnotation.Type".into()),
                        ..field("type", 2, Type::Enum, false, None)
                    },
                    message("points", 3, ".foxglove.Point2", true),
                    message("outline_color", 4, ".foxglove.Color", false),
                    message("fill_color", 6, ".foxglove.Color", false),
                    double("thickness", 7),
                ],
                enum_type: vec![points_type],
                ..DescriptorProto::default()
            },
            DescriptorProto {
                name: Some("Point2".into()),
                field: vec![double("x", 1), double("y", 2)],
                ..DescriptorProto::default()
            },
            colour_message(),
        ],
        syntax: Some("proto3".into()),
        ..FileDescriptorProto::default()
    };
    FileDescriptorSet { file: vec![google_time("timestamp", "Timestamp"), foxglove] }.encode_to_vec()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_survives_the_binary_form_and_bad_ones_are_named() {
        let frame = CentresFrame {
            frame: 77,
            timestamp_us: 1_234_567,
            cameras: vec![
                Some(CameraCentres { status: 1, markers: vec![Centre(1.0 / 3.0, 2_047.999_984_741_211, 9, 2)] }),
                None,
                Some(CameraCentres { status: 0, markers: vec![] }),
            ],
        };
        let mut proto = CentresFrameProto::default();
        proto.fill(&frame);
        let bytes = proto.encode_to_vec();
        let back = CentresFrameProto::decode(bytes.as_slice()).unwrap().to_frame().unwrap();
        assert_eq!(back, frame, "bit for bit");
        // Reused for a smaller frame, nothing of the larger one is left.
        proto.fill(&CentresFrame { frame: 78, timestamp_us: 5, cameras: vec![None, None] });
        assert!(proto.cameras.is_empty());
        let mut bad = CentresFrameProto::decode(bytes.as_slice()).unwrap();
        bad.cameras[0].area.pop();
        assert!(bad.to_frame().unwrap_err().contains("differ in length"));
        let mut bad = CentresFrameProto::decode(bytes.as_slice()).unwrap();
        bad.cameras[1].camera = 9;
        assert!(bad.to_frame().unwrap_err().contains("camera 9 of a rig of 3"));
        let set = FileDescriptorSet::decode(centres_descriptor().as_slice()).unwrap();
        assert_eq!(set.file[0].message_type[0].name.as_deref(), Some("CentresFrame"));
    }

    #[test]
    fn points_survive_the_binary_form_and_bad_ones_are_named() {
        let marker = |track: u64, label: Option<&str>, views: Vec<[u32; 2]>| TrackedMarker {
            track,
            position: [1.0 / 3.0, -2.5e-7, 4.0],
            rms_px: 0.125,
            cameras: views.len().max(2),
            label: label.map(Into::into),
            views,
        };
        for points in [
            vec![marker(3, None, vec![]), marker(9, None, vec![])],
            vec![marker(3, Some("LFHD"), vec![]), marker(u64::MAX, None, vec![])],
            vec![marker(1, None, vec![[0, 17], [3, 2]]), marker(2, None, vec![]), marker(4, None, vec![[1, 0]])],
            vec![],
        ] {
            let frame = PointsFrame { frame: 5, timestamp_us: 10_000, points };
            let mut proto = PointsFrameProto::default();
            proto.fill(&frame);
            let back = PointsFrameProto::decode(proto.encode_to_vec().as_slice()).unwrap().to_frame().unwrap();
            assert_eq!(back, frame, "bit for bit");
        }
        let frame = PointsFrame { frame: 1, timestamp_us: 0, points: vec![marker(1, None, vec![[0, 1]])] };
        let mut proto = PointsFrameProto::default();
        proto.fill(&frame);
        let mut bad = proto.clone();
        bad.z.push(1.0);
        assert!(bad.to_frame().unwrap_err().contains("z has 2 values for 1 tracks"));
        let mut bad = proto.clone();
        bad.views.pop();
        assert!(bad.to_frame().unwrap_err().contains("view_counts give 1 views"));
        let mut bad = proto.clone();
        bad.label = vec!["a".into(), "b".into()];
        assert!(bad.to_frame().unwrap_err().contains("label has 2 values"));
        let set = FileDescriptorSet::decode(points_descriptor().as_slice()).unwrap();
        assert_eq!(set.file[0].message_type[0].name.as_deref(), Some("PointsFrame"));
    }

    #[test]
    fn annotations_carry_every_centre_at_the_frame_time() {
        let packets = [CameraCentres { status: 0, markers: vec![Centre(1.5, 2.5, 4, 0), Centre(10.0, 20.0, 4, 0)] }];
        let mut a = ImageAnnotationsProto::default();
        a.fill(&packets, 2_000_003);
        let back = ImageAnnotationsProto::decode(a.encode_to_vec().as_slice()).unwrap();
        let p = &back.points[0];
        assert_eq!(p.points, vec![Point2Proto { x: 1.5, y: 2.5 }, Point2Proto { x: 10.0, y: 20.0 }]);
        assert_eq!(p.timestamp, Some(prost_types::Timestamp { seconds: 2, nanos: 3000 }));
        a.fill(&[], 0);
        assert!(a.points[0].points.is_empty(), "a missing packet draws nothing");
        let set = FileDescriptorSet::decode(annotations_descriptor().as_slice()).unwrap();
        assert_eq!(set.file[1].message_type[0].name.as_deref(), Some("ImageAnnotations"));
    }
}
