//! EDS and DCF files: nerve's reader against python canopen's (the same files, the same
//! objects, values and device information), the simulated drive against its own EDS
//! (configs/drives/nerve-drive-sim.eds, object by object over SDO), and the check of a file
//! against what the master needs, with each problem named.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use nerve_can::Frame;
use nerve_can::testing::require_python_modules;
use nerve_cia402::codec::{Expedited, Message, SdoRequest, SdoResponse};
use nerve_cia402::eds::{DataType, DriveNeeds, Eds, drive_problems};
use nerve_cia402::{AbortCode, Address, SimDrive};
use serde_json::{Value, json};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn sim_eds() -> PathBuf {
    root().join("configs/drives/nerve-drive-sim.eds")
}

fn foreign_dcf() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/eds/foreign-drive.dcf")
}

/// What nerve's reader holds, in the shape tests/python/eds_dump.py prints.
fn rust_dump(eds: &Eds, node: Option<u8>) -> Value {
    let node = eds.node_id.or(node);
    let value = |raw: &Option<String>, v: &nerve_cia402::eds::Variable| -> Value {
        match raw {
            None => Value::Null,
            Some(r) if v.data_type.is_integer() => {
                let mut only = v.clone();
                only.default = Some(r.clone());
                only.parameter_value = None;
                json!(only.integer(node).unwrap().unwrap())
            }
            Some(r) => json!(r),
        }
    };
    let mut objects = BTreeMap::new();
    for o in eds.objects.values() {
        for v in o.subs.values() {
            objects.insert(
                format!("{:04x}:{:02x}", v.address.index, v.address.sub),
                json!({
                    "name": v.name,
                    "data_type": v.data_type.0,
                    "access": v.access.code(),
                    "pdo_mappable": v.pdo_mappable,
                    "default": value(&v.default, v),
                    "value": value(&v.parameter_value, v),
                }),
            );
        }
    }
    let d = &eds.device;
    json!({
        "node_id": eds.node_id,
        "vendor_number": d.vendor_number,
        "product_number": d.product_number,
        "revision_number": d.revision_number,
        "nr_of_rx_pdo": d.nr_of_rx_pdo,
        "nr_of_tx_pdo": d.nr_of_tx_pdo,
        "baud_rates_kbit": d.baud_rates_kbit,
        "objects": objects,
    })
}

fn python_dump(path: &Path, node: Option<u8>) -> Value {
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/python/eds_dump.py");
    let node = node.map_or("-".to_owned(), |n| n.to_string());
    let out = Command::new("python3")
        .arg(&script)
        .arg(path)
        .arg(&node)
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn python_canopen_reads_the_same_objects_from_the_same_files() {
    if !require_python_modules(&[("canopen", "2.4.1")]) {
        return;
    }
    for (path, node) in [(sim_eds(), Some(5)), (foreign_dcf(), None)] {
        let eds = Eds::load(&path).unwrap();
        let ours = rust_dump(&eds, node);
        let theirs = python_dump(&path, node);
        let (o, t) = (&ours["objects"], &theirs["objects"]);
        let keys = |v: &Value| v.as_object().unwrap().keys().cloned().collect::<Vec<_>>();
        assert_eq!(keys(o), keys(t), "{}: the objects", path.display());
        for key in keys(o) {
            assert_eq!(o[&key], t[&key], "{}: {key}", path.display());
        }
        assert_eq!(ours, theirs, "{}", path.display());
        assert!(keys(o).len() > 60, "{}", keys(o).len());
    }
}

/// SDO `request` to the drive; its answer.
fn ask(drive: &mut SimDrive, request: SdoRequest) -> SdoResponse {
    let node = drive.status().node;
    let mut out: Vec<Frame> = Vec::new();
    drive.on_frame(0, &request.encode(node), &mut out);
    let answer = out.iter().find_map(|f| match Message::decode(f) {
        Ok(Message::SdoResponse { response, .. }) => Some(response),
        _ => None,
    });
    answer.unwrap_or_else(|| panic!("no answer to {request:?}: {out:?}"))
}

/// A segmented upload of `at` from the drive, segment by segment with the toggle.
fn read_segmented(drive: &mut SimDrive, at: Address) -> String {
    let SdoResponse::UploadInitiated { size, .. } = ask(drive, SdoRequest::Upload { at }) else {
        panic!("{at}: not a segmented upload");
    };
    let mut bytes = Vec::new();
    let mut toggle = false;
    loop {
        let SdoResponse::UploadSegment {
            toggle: t,
            data,
            len,
            last,
        } = ask(drive, SdoRequest::UploadSegment { toggle })
        else {
            panic!("{at}: not a segment");
        };
        assert_eq!(t, toggle);
        bytes.extend_from_slice(&data[..usize::from(len)]);
        toggle = !toggle;
        if last {
            break;
        }
    }
    assert_eq!(size, Some(bytes.len() as u32));
    String::from_utf8(bytes).unwrap()
}

fn bytes_of(t: DataType) -> u8 {
    match t {
        DataType::BOOLEAN | DataType::INTEGER8 | DataType::UNSIGNED8 => 1,
        DataType::INTEGER16 | DataType::UNSIGNED16 => 2,
        DataType::INTEGER32 | DataType::UNSIGNED32 | DataType::REAL32 => 4,
        other => panic!("{other} in the simulated drive's EDS"),
    }
}

#[test]
fn the_simulated_drive_is_what_its_eds_says() {
    let eds = Eds::load(&sim_eds()).unwrap();
    let node = 5;
    let mut drive = SimDrive::new(common::drive_config(node)).unwrap();
    drive.power_on(0, &mut Vec::<Frame>::new());
    let mut checked = 0;
    let mut wrong = Vec::new();
    for object in eds.objects.values() {
        for v in object.subs.values() {
            let at = v.address;
            // A string longer than 4 bytes comes by a segmented upload.
            if v.data_type == DataType::VISIBLE_STRING {
                assert_eq!(
                    read_segmented(&mut drive, at),
                    v.default.as_deref().unwrap()
                );
                checked += 1;
                continue;
            }
            let size = bytes_of(v.data_type);
            match ask(&mut drive, SdoRequest::Upload { at }) {
                SdoResponse::Upload { data, .. } => {
                    assert_eq!(data.size(), size, "{at} {}", v.name);
                    if let Some(default) = v.integer(Some(node)).unwrap() {
                        let mask = if size == 4 {
                            u32::MAX
                        } else {
                            (1 << (8 * size)) - 1
                        };
                        if data.value() != default as u32 & mask {
                            wrong.push(format!(
                                "{at} {}: {:#x}, the EDS {default:#x}",
                                v.name,
                                data.value()
                            ));
                        }
                    }
                }
                other => panic!("{at} {}: {other:?}", v.name),
            }
            if !v.access.writable() {
                let write = SdoRequest::Download {
                    at,
                    data: Expedited::new(0, size),
                    size_indicated: true,
                };
                assert_eq!(
                    ask(&mut drive, write),
                    SdoResponse::Abort {
                        at,
                        code: AbortCode::READ_ONLY
                    },
                    "{at} {}",
                    v.name
                );
            }
            checked += 1;
        }
    }
    assert!(wrong.is_empty(), "{wrong:#?}");
    assert!(checked > 100, "{checked}");
    // What the file does not name, the drive does not have.
    for at in [
        Address {
            index: 0x1020,
            sub: 0,
        },
        Address {
            index: 0x1404,
            sub: 1,
        },
        Address {
            index: 0x2000,
            sub: 0,
        },
        Address {
            index: 0x6073,
            sub: 0,
        },
    ] {
        assert!(!eds.has(at));
        assert!(matches!(
            ask(&mut drive, SdoRequest::Upload { at }),
            SdoResponse::Abort { code, .. } if code == AbortCode::NO_OBJECT
        ));
    }
}

fn needs(node: u8) -> DriveNeeds {
    DriveNeeds {
        node,
        writes_quick_stop_option: true,
        writes_fault_reaction_option: false,
        writes_quick_stop_deceleration: false,
        bitrate: 1_000_000,
    }
}

#[test]
fn both_files_describe_drives_the_master_can_run() {
    let sim = Eds::load(&sim_eds()).unwrap();
    assert_eq!(drive_problems(&sim, &needs(5)), Vec::<String>::new());
    let foreign = Eds::load(&foreign_dcf()).unwrap();
    assert_eq!(drive_problems(&foreign, &needs(3)), Vec::<String>::new());
    // A quick stop ramp the cell would write to a drive that has no 0x6085.
    let ramp = DriveNeeds {
        writes_quick_stop_deceleration: true,
        ..needs(3)
    };
    assert_eq!(
        drive_problems(&foreign, &ramp),
        ["0x6085:00 quick stop deceleration: absent"]
    );
    assert_eq!(
        drive_problems(&sim, &DriveNeeds { node: 5, ..ramp }),
        Vec::<String>::new()
    );
    assert_eq!(foreign.device.vendor_name.as_deref(), Some("Acme Motion"));
    assert_eq!(foreign.node_id, Some(3));
}

/// The foreign drive's DCF with `from` replaced by `to` (which must occur).
fn edited(from: &str, to: &str) -> Eds {
    let text = std::fs::read_to_string(foreign_dcf()).unwrap();
    assert!(text.contains(from), "{from}");
    Eds::parse(&text.replacen(from, to, 1)).unwrap()
}

#[test]
fn a_file_the_master_cannot_work_with_is_refused_naming_each_object() {
    let cases = [
        // Torque actual value not mappable.
        (
            "ParameterName=Torque actual value\nObjectType=0x7\nDataType=0x0003\nAccessType=ro\nDefaultValue=0\nPDOMapping=1",
            "ParameterName=Torque actual value\nObjectType=0x7\nDataType=0x0003\nAccessType=ro\nDefaultValue=0\nPDOMapping=0",
            "0x6077:00 torque actual value: AccessType=ro, PDOMapping=0; the master needs it mapped into a TPDO",
        ),
        // Target torque read-only.
        (
            "ParameterName=Target torque\nObjectType=0x7\nDataType=0x0003\nAccessType=rww",
            "ParameterName=Target torque\nObjectType=0x7\nDataType=0x0003\nAccessType=ro",
            "0x6071:00 target torque: AccessType=ro",
        ),
        // Position in 16 bits.
        (
            "ParameterName=Position actual value\nObjectType=0x7\nDataType=0x0004",
            "ParameterName=Position actual value\nObjectType=0x7\nDataType=0x0003",
            "0x6064:00 position actual value: INTEGER16 (0x0003), the master needs INTEGER32 (0x0004)",
        ),
        // The static TPDO1 without the torque.
        (
            "Mapped object 3\nDataType=0x0007\nAccessType=const\nDefaultValue=0x60770010",
            "Mapped object 3\nDataType=0x0007\nAccessType=const\nDefaultValue=0x606C0020",
            "TPDO1 mapping 0x1a00 is read-only (const) and maps [0x6041:00 (16 bits), 0x6064:00 (32 bits), 0x606c:00 (32 bits)]; the cell needs [0x6041:00 (16 bits), 0x6064:00 (32 bits), 0x6077:00 (16 bits)]",
        ),
        // No reaction to losing the master.
        (
            "[6007]\nParameterName=Abort connection option code",
            "[6008]\nParameterName=Abort connection option code",
            "0x6007:00 abort connection option code (its reaction to losing the master): absent",
        ),
        // Not at the cell's bitrate.
        (
            "BaudRate_1000=1",
            "BaudRate_1000=0",
            "[DeviceInfo] lists [125, 250, 500] kbit/s, not the cell's 1000 kbit/s",
        ),
        // Configured for another node.
        ("NodeID=3", "NodeID=4", "the DCF configures node 4"),
    ];
    for (from, to, expected) in cases {
        let mut text = std::fs::read_to_string(foreign_dcf()).unwrap();
        if from == "[6007]\nParameterName=Abort connection option code" {
            // Listed objects must have sections: drop it from the list too.
            text = text.replace("=0x6007\n", "=0x6008\n");
        }
        assert!(text.contains(from), "{from}");
        let eds = Eds::parse(&text.replacen(from, to, 1)).unwrap();
        let problems = drive_problems(&eds, &needs(3));
        assert!(
            problems.iter().any(|p| p.contains(expected)),
            "{expected}\n{problems:#?}"
        );
    }
    // The quick stop option the cell writes must be writable.
    let eds = edited(
        "ParameterName=Quick stop option code\nObjectType=0x7\nDataType=0x0003\nAccessType=rw",
        "ParameterName=Quick stop option code\nObjectType=0x7\nDataType=0x0003\nAccessType=ro",
    );
    let problems = drive_problems(&eds, &needs(3));
    assert_eq!(
        problems,
        [
            "0x605a:00 quick stop option code: AccessType=ro, PDOMapping=0; the master needs it written by SDO"
        ]
    );
}

#[test]
fn names_are_case_insensitive_and_compact_arrays_expand() {
    let text = "[1016]\nparametername=Consumer heartbeat time\nOBJECTTYPE=0x8\nCompactSubObj=3\n\
                DataType=0x0007\nAccessType=RW\nDefaultValue=0\nPDOMapping=0\n\
                [1017]\nParameterName=Producer heartbeat time\nDataType=6\nAccessType=rw\n\
                DefaultValue=010\n";
    let eds = Eds::parse(text).unwrap();
    let o = &eds.objects[&0x1016];
    assert_eq!(o.subs.len(), 4);
    assert_eq!(o.subs[&0].data_type, DataType::UNSIGNED8);
    assert_eq!(o.subs[&3].name, "Consumer heartbeat time3");
    assert!(o.subs[&3].access.writable());
    let v = eds
        .get(Address {
            index: 0x1017,
            sub: 0,
        })
        .unwrap();
    assert_eq!(
        v.integer(None),
        Ok(Some(8)),
        "CiA 306: a leading 0 is octal"
    );
}

/// A cell whose drives' EDS says `0x6072` (max torque) is below the cell's torque limit in
/// per mille: the drive would clip the torque the plant lets through, silently.
#[test]
fn a_torque_limit_the_drive_would_clip_is_refused_at_load() {
    let dir = std::env::temp_dir().join(format!("nerve-eds-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let eds = root().join("tools/peers/acme-ax40.eds");
    let cell = |gear: f64| {
        let path = dir.join(format!("gear-{gear}.toml"));
        std::fs::write(
            &path,
            format!(
                "extends = \"{}\"\n[drive_sim]\nenabled = false\n\
                 [[plant.cia402.drive]]\njoint = 1\nnode = 5\ngear_ratio = {gear}\n\
                 increments_per_rev = 1048576\neds = \"{e}\"\n\
                 [[plant.cia402.drive]]\njoint = 2\nnode = 6\ngear_ratio = 80.0\n\
                 increments_per_rev = 10000\neds = \"{e}\"\n",
                root().join("configs/paper-two-link-cia402.toml").display(),
                e = eds.display()
            ),
        )
        .unwrap();
        let cell = nerve_config::CellConfig::load(&path).unwrap();
        nerve_cia402::cell::problems(&cell)
    };
    // Gear 60: 300 N m is 2778 per mille of 1.8 N m, inside 3000.
    assert!(cell(60.0).is_empty(), "{:?}", cell(60.0));
    let problems = cell(50.0);
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!(problems.len(), 1, "{problems:?}");
    assert_eq!(problems[0].key, "plant.cia402.drive[0].eds");
    assert!(
        problems[0].message.contains(
            "0x6072:00 max torque is 3000 per mille of the rated torque (1800 mN m) by its \
             DefaultValue, and robot.torque_limit of joint 1 (300 N m) is 3333 per mille: the \
             drive would clip it silently"
        ),
        "{}",
        problems[0].message
    );
}
