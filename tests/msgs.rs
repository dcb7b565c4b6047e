//! The Rust message structs and the `.msg` files of `msg/` agree field for field:
//! every message of the palpate_msgs package is parsed, and the struct's serde
//! field names, in order, and the kind of each field (array, string, bool, number,
//! nested message) must match.

use palpate::msgs::{
    ContactState, CouplingState, DeformedMesh, HapticAnswer, LoopEvent, MeshTopology, ToolContact,
    ToolCoupling,
};
use serde_json::Value;
use std::path::Path;

fn parse_msg(path: &Path) -> Vec<(String, String)> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .map(|l| l.split('#').next().unwrap_or("").trim())
        .filter(|l| !l.is_empty())
        .map(|l| {
            let mut it = l.split_whitespace();
            let ty = it.next().unwrap().to_string();
            let name = it
                .next()
                .unwrap_or_else(|| panic!("{}: '{l}' has no field name", path.display()))
                .to_string();
            (ty, name)
        })
        // Constants (`uint8 POSE=0`) are not serialised: they are associated consts.
        .filter(|(_, name)| !name.contains('='))
        .collect()
}

fn kind_of_msg_type(ty: &str) -> &'static str {
    if ty.ends_with(']') {
        return "array";
    }
    match ty {
        "string" => "string",
        "bool" => "bool",
        "int8" | "uint8" | "int16" | "uint16" | "int32" | "uint32" | "int64" | "uint64"
        | "float32" | "float64" | "byte" | "char" => "number",
        _ => "object",
    }
}

fn kind_of_json(v: &Value) -> &'static str {
    match v {
        Value::Array(_) => "array",
        Value::String(_) => "string",
        Value::Bool(_) => "bool",
        Value::Number(_) => "number",
        Value::Object(_) => "object",
        Value::Null => "null",
    }
}

fn check(name: &str, v: Value) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("msg/msg")
        .join(format!("{name}.msg"));
    let fields = parse_msg(&path);
    let Value::Object(map) = v else {
        panic!("{name} is not a struct")
    };
    let rust: Vec<(&String, &Value)> = map.iter().collect();
    assert_eq!(
        rust.len(),
        fields.len(),
        "{name}: Rust has {:?}, .msg has {:?}",
        rust.iter().map(|r| r.0).collect::<Vec<_>>(),
        fields
    );
    for ((rname, rv), (ty, fname)) in rust.iter().zip(&fields) {
        assert_eq!(*rname, fname, "{name}: field order or name differs");
        assert_eq!(
            kind_of_json(rv),
            kind_of_msg_type(ty),
            "{name}.{fname}: .msg type {ty}, Rust kind {}",
            kind_of_json(rv)
        );
    }
}

#[test]
fn palpate_msgs_match_their_msg_files() {
    check(
        "DeformedMesh",
        serde_json::to_value(DeformedMesh::default()).unwrap(),
    );
    check(
        "MeshTopology",
        serde_json::to_value(MeshTopology::default()).unwrap(),
    );
    check(
        "ToolContact",
        serde_json::to_value(ToolContact::default()).unwrap(),
    );
    check(
        "ContactState",
        serde_json::to_value(ContactState::default()).unwrap(),
    );
    check(
        "LoopEvent",
        serde_json::to_value(LoopEvent::default()).unwrap(),
    );
    check(
        "ToolCoupling",
        serde_json::to_value(ToolCoupling::default()).unwrap(),
    );
    check(
        "CouplingState",
        serde_json::to_value(CouplingState::default()).unwrap(),
    );
    check(
        "HapticAnswer",
        serde_json::to_value(HapticAnswer::default()).unwrap(),
    );
    // Every .msg file of the package is covered, and listed in CMakeLists.txt.
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("msg");
    let cmake = std::fs::read_to_string(dir.join("CMakeLists.txt")).unwrap();
    let mut n = 0;
    for e in std::fs::read_dir(dir.join("msg")).unwrap() {
        let f = e.unwrap().file_name().into_string().unwrap();
        assert!(
            [
                "DeformedMesh.msg",
                "MeshTopology.msg",
                "ToolContact.msg",
                "ContactState.msg",
                "LoopEvent.msg",
                "ToolCoupling.msg",
                "CouplingState.msg",
                "HapticAnswer.msg"
            ]
            .contains(&f.as_str()),
            "{f} has no Rust struct"
        );
        assert!(
            cmake.contains(&format!("\"msg/{f}\"")),
            "{f} is not in rosidl_generate_interfaces"
        );
        n += 1;
    }
    assert_eq!(n, 8);
    let pkg = std::fs::read_to_string(dir.join("package.xml")).unwrap();
    assert!(pkg.contains("<name>palpate_msgs</name>") && pkg.contains("rosidl_interface_packages"));
}

#[test]
fn a_changed_struct_would_fail() {
    // The checker itself: a struct with a swapped field order is caught.
    let mut m = serde_json::Map::new();
    m.insert("tick".into(), Value::from(0));
    m.insert(
        "header".into(),
        serde_json::json!({"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""}),
    );
    m.insert("positions".into(), Value::Array(vec![]));
    let r = std::panic::catch_unwind(|| check("DeformedMesh", Value::Object(m)));
    assert!(r.is_err());
}
