//! DDS Security inside the process: a secured participant whose DDS entities are
//! created on two threads at once must not deadlock.
//!
//! RustDDS 0.15.1 took the security plugins' lock and then the participant's when
//! it made a DataReader or DataWriter, and the two in the other order when it made a
//! Topic; ros2-client's `spin` task makes a reader while `palpate serve`'s thread
//! makes its service topics, and about one secure server in thirty matched no peer
//! for its whole run (`vendor/README.md`, section 3). Here two threads of one
//! participant (loopback only) make topics with readers and writers side by side,
//! many times over; a watchdog fails the test if they have not finished after a
//! minute (they take well under a second each when nothing blocks). The keystore is
//! made by `tests/interop/make_keystore.sh` (needs `openssl` and `bash`).

use palpate::ros::node::open_node;
use palpate::ros::security::Enclave;
use ros2_client::{MessageTypeName, Name};
use std::path::Path;
use std::sync::mpsc;
use std::time::Duration;

/// Topics (each with a reader and a writer) per thread.
const PER_THREAD: usize = 60;

#[test]
fn secure_entities_made_on_two_threads_at_once_do_not_deadlock() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let ks = dir.path().join("keystore");
    let made = std::process::Command::new("bash")
        .arg(root.join("tests/interop/make_keystore.sh"))
        .arg(&ks)
        .arg("/palpate")
        .output()
        .expect("bash runs tests/interop/make_keystore.sh");
    assert!(
        made.status.success(),
        "make_keystore.sh (needs openssl): {}",
        String::from_utf8_lossy(&made.stderr)
    );
    let enclave = Enclave::open(&ks.join("enclaves/palpate")).unwrap();
    // Domain 0 is that of every interop test; 87 keeps this one to itself.
    let (context, node) = open_node(87, true, Some(&enclave), "/", "threads").unwrap();
    let (done_tx, done_rx) = mpsc::channel();
    let qos = ros2_client::DEFAULT_SUBSCRIPTION_QOS;
    for side in 0..2 {
        let context = context.clone();
        let done = done_tx.clone();
        let qos = qos.clone();
        std::thread::spawn(move || {
            let mut node = context
                .new_node(
                    ros2_client::NodeName::new("/", &format!("side{side}")).unwrap(),
                    ros2_client::NodeOptions::new().start_parameter_services(false),
                )
                .unwrap();
            let mut kept = Vec::new();
            for k in 0..PER_THREAD {
                let name = Name::new("/", &format!("t{side}_{k}")).unwrap();
                let topic = node
                    .create_topic(&name, MessageTypeName::new("std_msgs", "Bool"), &qos)
                    .unwrap();
                let sub = node.create_subscription::<bool>(&topic, None).unwrap();
                let publ = node.create_publisher::<bool>(&topic, None).unwrap();
                kept.push((sub, publ));
            }
            let _ = done.send(side);
        });
    }
    drop(done_tx);
    for _ in 0..2 {
        if done_rx.recv_timeout(Duration::from_secs(60)).is_err() {
            // Dropping the node or the context would wait for the locks too.
            std::mem::forget(node);
            std::mem::forget(context);
            panic!(
                "the two threads making secure DDS entities did not finish within 60 s: \
                 deadlocked (vendor/README.md, section 3)"
            );
        }
    }
}
