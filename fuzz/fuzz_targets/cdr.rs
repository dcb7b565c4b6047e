//! A sample as the node's DDS readers get it (the serialized payload of a DATA
//! submessage: encapsulation header, then the body), decoded as they decode it
//! (`palpate::ros::wire`). The first byte picks the reader, modulo 7: 0 a tool's
//! pose (then validated and encoded for the recording, as the input task does);
//! 1-3 the `reset` request (`std_srvs/Trigger`) and 4-6 the `pause` request
//! (`std_srvs/SetBool`), under the enhanced, cyclone and basic service mappings.
use palpate::msgs::{SetBoolRequest, TriggerRequest};
use palpate::ros::wire::ServiceMapping;
use palpate::ros::wire::{decode_pose, decode_request};

fn main() {
    afl::fuzz!(|data: &[u8]| {
        let Some((&pick, sample)) = data.split_first() else {
            return;
        };
        let mapping = [
            ServiceMapping::Enhanced,
            ServiceMapping::Cyclone,
            ServiceMapping::Basic,
        ];
        match pick % 7 {
            0 => {
                if let Ok(msg) = decode_pose(sample) {
                    let (p, q) = (msg.pose.position, msg.pose.orientation);
                    let _ = palpate::contact::pose::validate_pose(
                        [p.x, p.y, p.z],
                        [q.x, q.y, q.z, q.w],
                    );
                    let _ = palpate::msgs::schema::to_cdr(&msg);
                }
            }
            k @ 1..=3 => {
                let _ = decode_request::<TriggerRequest>(
                    "reset request",
                    sample,
                    mapping[k as usize - 1],
                );
            }
            k => {
                let _ = decode_request::<SetBoolRequest>(
                    "pause request",
                    sample,
                    mapping[k as usize - 4],
                );
            }
        }
    });
}
