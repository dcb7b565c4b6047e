//! A sample as the node's DDS readers get it (the serialized payload of a DATA
//! submessage: encapsulation header, then the body), decoded as they decode it
//! (`palpate::ros::wire`). The first byte picks the reader, modulo 7: 0 a tool's
//! pose (then validated and encoded for the recording, as the input task does);
//! 1-3 the `reset` request (`std_srvs/Trigger`) and 4-6 the `pause` request
//! (`std_srvs/SetBool`), under the enhanced, cyclone and basic service mappings.
mod common;
mod targets;

fn main() {
    afl::fuzz!(|data: &[u8]| targets::cdr(data));
}
