//! What the node's DDS readers decode, as functions of the bytes of one sample: a
//! pose on `tool/<name>/pose`, and a request of the `reset` or `pause` service under
//! each service mapping. Peers no one here wrote hand the node these bytes; the fuzz
//! target `cdr` (and `tests/hostile_input.rs`) reach the decoding through these
//! functions, without a DDS participant.
//!
//! The steps are those of the readers (`ros2-client` 0.12 over RustDDS 0.15):
//! 1. the serialized payload of a DATA submessage is a 4-byte encapsulation header
//!    (representation identifier, options) then the body (RustDDS's
//!    [`SerializedPayload::from_bytes`]);
//! 2. a representation the reader does not accept drops the sample: a pose reader
//!    (RustDDS's [`CDRDeserializerAdapter`]) takes CDR big- and little-endian and
//!    PL_CDR little-endian, a service reader CDR big- and little-endian;
//! 3. a pose is the CDR of [`PoseStamped`]; a request is, by mapping, `enhanced`: the
//!    CDR of the request alone; `cyclone`: rmw_cyclonedds's 16-byte header (the low
//!    half of the client's GUID and a sequence number) then the request; `basic`:
//!    the DDS-RPC `RequestHeader` (sample identity, instance name) then the request.
//!
//! One difference, on purpose: for `basic`, ros2-client 0.12.1 decodes the request
//! from the header's bytes rather than from those that follow it (`bytes.split_off`
//! keeps the head); here the request is decoded from what follows the header, as the
//! mapping means. The deserializer and the types are the node's own either way.

use crate::msgs::PoseStamped;
use ros2_client::dds::rustdds;
pub use ros2_client::ServiceMapping;
use rustdds::no_key::DeserializerAdapter;
use rustdds::serialization::deserialize_from_cdr_with_rep_id;
use rustdds::{CDRDeserializerAdapter, RepresentationIdentifier, SerializedPayload};
use serde::de::DeserializeOwned;
use serde::Deserialize;

/// A sample the node's reader would drop, and why.
#[derive(Debug, thiserror::Error)]
pub enum WireError {
    /// Fewer bytes than the encapsulation header.
    #[error("{reader}: {len} bytes, too short for a serialized payload (a 4-byte encapsulation header, then the body)")]
    Short {
        /// The reader (`pose`, `reset request`, ...).
        reader: &'static str,
        /// The sample's length.
        len: usize,
    },
    /// A representation identifier the reader does not accept.
    #[error(
        "{reader}: representation identifier {id:02x?} is not one this reader accepts ({accepted})"
    )]
    Encoding {
        /// The reader.
        reader: &'static str,
        /// The two bytes of the identifier.
        id: [u8; 2],
        /// What it accepts.
        accepted: &'static str,
    },
    /// The body does not decode as the reader's type.
    #[error("{reader}: the {part} does not decode: {reason}")]
    Decode {
        /// The reader.
        reader: &'static str,
        /// Which part of the body (`message`, `cyclone header`, ...).
        part: &'static str,
        /// The deserializer's message.
        reason: String,
    },
}

const POSE_ENCODINGS: &str = "CDR_BE 00 00, CDR_LE 00 01, PL_CDR_LE 00 03";
const SERVICE_ENCODINGS: &str = "CDR_BE 00 00, CDR_LE 00 01";

/// Step 1: the encapsulation header and the body.
fn payload(reader: &'static str, sample: &[u8]) -> Result<SerializedPayload, WireError> {
    SerializedPayload::from_bytes(&rustdds::bytes::Bytes::copy_from_slice(sample)).map_err(|_| {
        WireError::Short {
            reader,
            len: sample.len(),
        }
    })
}

/// Decodes a sample of a tool's pose topic as the node's pose reader does.
pub fn decode_pose(sample: &[u8]) -> Result<PoseStamped, WireError> {
    const READER: &str = "pose";
    let p = payload(READER, sample)?;
    let id = p.representation_identifier;
    if !<CDRDeserializerAdapter<PoseStamped> as DeserializerAdapter<PoseStamped>>::supported_encodings()
        .contains(&id)
    {
        return Err(WireError::Encoding {
            reader: READER,
            id: [sample[0], sample[1]],
            accepted: POSE_ENCODINGS,
        });
    }
    <CDRDeserializerAdapter<PoseStamped> as DeserializerAdapter<PoseStamped>>::from_bytes(
        &p.value, id,
    )
    .map_err(|e| WireError::Decode {
        reader: READER,
        part: "message",
        reason: e.to_string(),
    })
}

/// rmw_cyclonedds's request header.
#[derive(Deserialize)]
#[allow(dead_code)] // read to be skipped, as the server does
struct CycloneHeader {
    guid_second_half: [u8; 8],
    sequence_number_high: i32,
    sequence_number_low: u32,
}

/// DDS-RPC's `RequestHeader`: the sample identity (GUID, sequence number) and an
/// instance name.
#[derive(Deserialize)]
#[allow(dead_code)]
struct BasicRequestHeader {
    writer_guid: [u8; 16],
    sequence_number_high: i32,
    sequence_number_low: u32,
    instance_name: String,
}

/// Decodes a sample of a service's request topic as the node's server does under
/// `mapping` (`reader` names the service in errors, e.g. `"reset request"`).
pub fn decode_request<R: DeserializeOwned>(
    reader: &'static str,
    sample: &[u8],
    mapping: ServiceMapping,
) -> Result<R, WireError> {
    let p = payload(reader, sample)?;
    let id = p.representation_identifier;
    if id != RepresentationIdentifier::CDR_BE && id != RepresentationIdentifier::CDR_LE {
        return Err(WireError::Encoding {
            reader,
            id: [sample[0], sample[1]],
            accepted: SERVICE_ENCODINGS,
        });
    }
    let bytes = &p.value[..];
    let err = |part: &'static str| {
        move |e: rustdds::serialization::Error| WireError::Decode {
            reader,
            part,
            reason: e.to_string(),
        }
    };
    let body = match mapping {
        ServiceMapping::Enhanced => bytes,
        ServiceMapping::Cyclone => {
            let (_, n) = deserialize_from_cdr_with_rep_id::<CycloneHeader>(bytes, id)
                .map_err(err("cyclone header"))?;
            bytes.get(n..).unwrap_or(&[])
        }
        ServiceMapping::Basic => {
            let (_, n) = deserialize_from_cdr_with_rep_id::<BasicRequestHeader>(bytes, id)
                .map_err(err("request header"))?;
            bytes.get(n..).unwrap_or(&[])
        }
    };
    deserialize_from_cdr_with_rep_id::<R>(body, id)
        .map(|(r, _)| r)
        .map_err(err("request"))
}
