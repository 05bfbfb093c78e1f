//! The binary form of `/primas/centres` (`record --log-format protobuf`): protobuf, which
//! Foxglove decodes natively from the schema stored in the file (a `FileDescriptorSet`),
//! as it does ROS 2 and its own schemas. Protobuf rather than flatbuffers: MCAP readers in
//! every language take it without generated code, and a frame's markers go in packed arrays
//! (x, y, area, flags), about 20 bytes a marker instead of JSON's 40 and with no text
//! formatting of numbers, the recorder's main cost.

use prost::Message;
use prost_types::field_descriptor_proto::{Label, Type};
use prost_types::{DescriptorProto, FieldDescriptorProto, FileDescriptorProto, FileDescriptorSet};

use super::{CameraCentres, Centre, CentresFrame};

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

/// The `FileDescriptorSet` stored as the schema: what Foxglove and any protobuf reader
/// decode the messages with.
pub fn centres_descriptor() -> Vec<u8> {
    let field = |name: &str, number: i32, ty: Type, repeated: bool, type_name: Option<&str>| FieldDescriptorProto {
        name: Some(name.into()),
        number: Some(number),
        label: Some(if repeated { Label::Repeated } else { Label::Optional } as i32),
        r#type: Some(ty as i32),
        type_name: type_name.map(Into::into),
        json_name: Some(name.into()),
        ..FieldDescriptorProto::default()
    };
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
    let file = FileDescriptorProto {
        name: Some("primas/centres.proto".into()),
        package: Some("primas".into()),
        message_type: vec![frame, camera],
        syntax: Some("proto3".into()),
        ..FileDescriptorProto::default()
    };
    FileDescriptorSet { file: vec![file] }.encode_to_vec()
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
}
