//! Protocol conformance of `dapf-ur`'s pure codecs: RTDE packages (`rtde`), the reverse
//! interface's commands (`reverse`) and the URScript control script (`script`).
//!
//! Every expected byte string here is written by hand from UR's RTDE guide (protocol
//! version 2, big-endian; `uint16 size` counts the 3-byte header) and the reverse-interface
//! description (8 big-endian int32), never produced by the crate's own encoders.
//! Round trips through the encoders are checked only in addition.

use std::panic::{catch_unwind, AssertUnwindSafe};

use dapf_ur::reverse::{self, Command, CommandError, ControlMode, MESSAGE_LEN};
use dapf_ur::rtde::{
    decode_client, decode_server, encode_client, encode_server, field, frame, offsets, split_names,
    ClientPackage, DataType, DecodeError, EncodeError, RecipeError, ServerPackage, Text,
    HEADER_LEN, MAX_PACKAGE_LEN, PROTOCOL_VERSION,
};
use dapf_ur::script::{ScriptError, ScriptParams, MARKER, SOCKET_NAME};
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

// ---------------------------------------------------------------------------------------
// Helpers
// ---------------------------------------------------------------------------------------

/// Concatenates hand-written pieces (headers as byte literals, text as `b"..."`).
fn cat(parts: &[&[u8]]) -> Vec<u8> {
    parts.concat()
}

/// `bytes` decodes (controller side) to `pkg`, and `pkg` encodes to exactly `bytes`
/// (appended after what is already in the buffer).
fn client_case(bytes: &[u8], pkg: &ClientPackage<'_>) {
    assert_eq!(
        decode_client(bytes).as_ref(),
        Ok(pkg),
        "decode_client({bytes:02X?})"
    );
    let mut out = vec![0xEE, 0xEE];
    encode_client(pkg, &mut out).unwrap();
    assert_eq!(
        &out[..2],
        &[0xEE, 0xEE],
        "encode_client overwrote the buffer's start"
    );
    assert_eq!(&out[2..], bytes, "encode_client({pkg:?})");
}

/// `bytes` decodes (client side) to `pkg`, and `pkg` encodes to exactly `bytes`.
fn server_case(bytes: &[u8], pkg: &ServerPackage<'_>) {
    assert_eq!(
        decode_server(bytes).as_ref(),
        Ok(pkg),
        "decode_server({bytes:02X?})"
    );
    let mut out = vec![0xEE, 0xEE];
    encode_server(pkg, &mut out).unwrap();
    assert_eq!(
        &out[..2],
        &[0xEE, 0xEE],
        "encode_server overwrote the buffer's start"
    );
    assert_eq!(&out[2..], bytes, "encode_server({pkg:?})");
}

/// `frame` sees one whole package of `len` bytes with this type and payload.
fn frames_as(bytes: &[u8], t: u8, payload: &[u8]) {
    assert_eq!(frame(bytes), Ok(Some((t, payload, bytes.len()))));
}

// ---------------------------------------------------------------------------------------
// 1. Every package type, both directions, against hand-written bytes
// ---------------------------------------------------------------------------------------

/// The type bytes, type names and field sizes are those of the RTDE guide.
#[test]
fn constants_and_type_table_match_the_guide() {
    assert_eq!(PROTOCOL_VERSION, 2);
    assert_eq!(HEADER_LEN, 3);
    assert_eq!(
        MAX_PACKAGE_LEN, 16_384,
        "the hand-written 0x4000/0x4001 sizes below assume it"
    );
    use dapf_ur::rtde::kind;
    assert_eq!(kind::REQUEST_PROTOCOL_VERSION, 86);
    assert_eq!(kind::GET_URCONTROL_VERSION, 118);
    assert_eq!(kind::SETUP_OUTPUTS, 79);
    assert_eq!(kind::SETUP_INPUTS, 73);
    assert_eq!(kind::START, 83);
    assert_eq!(kind::PAUSE, 80);
    assert_eq!(kind::DATA_PACKAGE, 85);
    assert_eq!(kind::TEXT_MESSAGE, 77);
    let table: [(&str, usize); 10] = [
        ("BOOL", 1),
        ("UINT8", 1),
        ("UINT32", 4),
        ("UINT64", 8),
        ("INT32", 4),
        ("DOUBLE", 8),
        ("VECTOR3D", 24),
        ("VECTOR6D", 48),
        ("VECTOR6INT32", 24),
        ("VECTOR6UINT32", 24),
    ];
    for (name, size) in table {
        let t = DataType::from_name(name).unwrap_or_else(|| panic!("{name} unknown"));
        assert_eq!(t.name(), name);
        assert_eq!(t.to_string(), name);
        assert_eq!(t.size(), size, "{name}");
    }
    assert_eq!(DataType::ALL.len(), table.len());
    assert_eq!(
        DataType::from_name("double"),
        None,
        "type names are case-sensitive"
    );
    assert_eq!(DataType::from_name("NOT_FOUND"), None);
}

/// `V`: client asks for version 2 (uint16), controller answers accepted 1 / 0 (uint8).
#[test]
fn request_protocol_version_both_directions() {
    let req = [0x00, 0x05, b'V', 0x00, 0x02];
    client_case(&req, &ClientPackage::RequestProtocolVersion { version: 2 });
    frames_as(&req, b'V', &[0x00, 0x02]);
    client_case(
        &[0x00, 0x05, b'V', 0x01, 0x02],
        &ClientPackage::RequestProtocolVersion { version: 258 },
    );

    server_case(
        &[0x00, 0x04, b'V', 0x01],
        &ServerPackage::ProtocolVersion { accepted: true },
    );
    server_case(
        &[0x00, 0x04, b'V', 0x00],
        &ServerPackage::ProtocolVersion { accepted: false },
    );
}

/// `v`: empty request; reply is four uint32 major, minor, bugfix, build (5.15.0.0 etc.).
#[test]
fn get_controller_version_both_directions() {
    client_case(&[0x00, 0x03, b'v'], &ClientPackage::GetControllerVersion);

    let reply = [
        0x00, 0x13, b'v', //
        0x00, 0x00, 0x00, 0x05, // major 5
        0x00, 0x00, 0x00, 0x0F, // minor 15
        0x00, 0x00, 0x00, 0x00, // bugfix 0
        0x00, 0x00, 0x00, 0x00, // build 0
    ];
    server_case(
        &reply,
        &ServerPackage::ControllerVersion {
            major: 5,
            minor: 15,
            bugfix: 0,
            build: 0,
        },
    );
    let cb3 = [
        0x00, 0x13, b'v', //
        0x00, 0x00, 0x00, 0x03, // 3
        0x00, 0x00, 0x00, 0x0E, // 14
        0x00, 0x00, 0x00, 0x03, // 3
        0x00, 0x12, 0xD6, 0x87, // 1 234 567
    ];
    server_case(
        &cb3,
        &ServerPackage::ControllerVersion {
            major: 3,
            minor: 14,
            bugfix: 3,
            build: 1_234_567,
        },
    );
}

/// `O`: float64 frequency + names (500 Hz = 0x407F400000000000); reply recipe id + types.
#[test]
fn setup_outputs_both_directions() {
    let req = cat(&[
        &[0x00, 0x1D, b'O'],
        &[0x40, 0x7F, 0x40, 0x00, 0x00, 0x00, 0x00, 0x00], // 500.0
        b"timestamp,actual_q",
    ]);
    assert_eq!(req.len(), 0x1D);
    client_case(
        &req,
        &ClientPackage::SetupOutputs {
            frequency: 500.0,
            names: "timestamp,actual_q",
        },
    );
    // 125 Hz = 0x405F400000000000, with the trailing comma clients may send.
    let req125 = cat(&[
        &[0x00, 0x1E, b'O'],
        &[0x40, 0x5F, 0x40, 0x00, 0x00, 0x00, 0x00, 0x00],
        b"actual_q,timestamp,",
    ]);
    assert_eq!(req125.len(), 0x1E);
    client_case(
        &req125,
        &ClientPackage::SetupOutputs {
            frequency: 125.0,
            names: "actual_q,timestamp,",
        },
    );
    // Frequency only, no names (size 11).
    client_case(
        &[0x00, 0x0B, b'O', 0x40, 0x7F, 0x40, 0, 0, 0, 0, 0],
        &ClientPackage::SetupOutputs {
            frequency: 500.0,
            names: "",
        },
    );

    let reply = cat(&[&[0x00, 0x13, b'O', 0x01], b"DOUBLE,VECTOR6D"]);
    assert_eq!(reply.len(), 0x13);
    server_case(
        &reply,
        &ServerPackage::OutputSetup {
            recipe_id: 1,
            types: "DOUBLE,VECTOR6D",
        },
    );
    let mut types = Vec::new();
    DataType::parse_list("DOUBLE,VECTOR6D", "timestamp,actual_q", &mut types).unwrap();
    assert_eq!(types, [DataType::Double, DataType::Vector6d]);

    // An unknown name is typed NOT_FOUND at its position.
    let nf = cat(&[&[0x00, 0x14, b'O', 0x01], b"DOUBLE,NOT_FOUND"]);
    assert_eq!(nf.len(), 0x14);
    let Ok(ServerPackage::OutputSetup {
        recipe_id: 1,
        types: t,
    }) = decode_server(&nf)
    else {
        panic!("{:?}", decode_server(&nf));
    };
    assert_eq!(
        DataType::parse_list(t, "timestamp,no_such_variable", &mut types),
        Err(RecipeError::NotFound {
            index: 1,
            name: "no_such_variable".into()
        })
    );
}

/// `I`: names; reply recipe id + types, `IN_USE` where another client has the input.
#[test]
fn setup_inputs_both_directions() {
    let req = cat(&[&[0x00, 0x18, b'I'], b"input_int_register_24"]);
    assert_eq!(req.len(), 0x18);
    client_case(
        &req,
        &ClientPackage::SetupInputs {
            names: "input_int_register_24",
        },
    );
    client_case(
        &[0x00, 0x03, b'I'],
        &ClientPackage::SetupInputs { names: "" },
    );

    server_case(
        &[0x00, 0x09, b'I', 0x02, b'I', b'N', b'T', b'3', b'2'],
        &ServerPackage::InputSetup {
            recipe_id: 2,
            types: "INT32",
        },
    );
    let in_use = cat(&[&[0x00, 0x0A, b'I', 0x00], b"IN_USE"]);
    assert_eq!(in_use.len(), 0x0A);
    server_case(
        &in_use,
        &ServerPackage::InputSetup {
            recipe_id: 0,
            types: "IN_USE",
        },
    );
    let mut types = Vec::new();
    assert_eq!(
        DataType::parse_list("IN_USE", "input_int_register_24", &mut types),
        Err(RecipeError::InUse {
            index: 0,
            name: "input_int_register_24".into()
        })
    );
}

/// `S` / `P`: empty requests; replies a uint8 accepted flag.
#[test]
fn start_and_pause_both_directions() {
    client_case(&[0x00, 0x03, b'S'], &ClientPackage::Start);
    client_case(&[0x00, 0x03, b'P'], &ClientPackage::Pause);
    server_case(
        &[0x00, 0x04, b'S', 0x01],
        &ServerPackage::Started { accepted: true },
    );
    server_case(
        &[0x00, 0x04, b'S', 0x00],
        &ServerPackage::Started { accepted: false },
    );
    server_case(
        &[0x00, 0x04, b'P', 0x01],
        &ServerPackage::Paused { accepted: true },
    );
    server_case(
        &[0x00, 0x04, b'P', 0x00],
        &ServerPackage::Paused { accepted: false },
    );
}

/// An `accepted` byte other than 0 / 1 is refused (BadFlag), keeping decoding canonical.
#[test]
fn accepted_flags_other_than_0_and_1_are_refused() {
    for t in [b'V', b'S', b'P'] {
        for value in [0x02, 0x04, 0x80, 0xFF] {
            let bytes = [0x00, 0x04, t, value];
            assert_eq!(
                decode_server(&bytes),
                Err(DecodeError::BadFlag {
                    kind: char::from(t),
                    value
                }),
                "{bytes:02X?}"
            );
        }
    }
}

/// `U`: recipe id + DOUBLE, VECTOR6D, INT32, UINT32 fields read back via `offsets`/`field`.
#[test]
fn data_package_fields_read_through_offsets() {
    #[rustfmt::skip]
    let bytes: [u8; 68] = [
        0x00, 0x44, b'U', 0x01,
        // DOUBLE 1.5
        0x3F, 0xF8, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
        // VECTOR6D [0.0, 1.0, -1.0, 2.0, 0.5, -2.5]
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
        0x3F, 0xF0, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
        0xBF, 0xF0, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
        0x40, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
        0x3F, 0xE0, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
        0xC0, 0x04, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
        // INT32 -3
        0xFF, 0xFF, 0xFF, 0xFD,
        // UINT32 2 147 483 649
        0x80, 0x00, 0x00, 0x01,
    ];
    let fields = &bytes[4..];
    server_case(
        &bytes,
        &ServerPackage::Data {
            recipe_id: 1,
            fields,
        },
    );
    client_case(
        &bytes,
        &ClientPackage::Data {
            recipe_id: 1,
            fields,
        },
    );

    let mut types = Vec::new();
    DataType::parse_list(
        "DOUBLE,VECTOR6D,INT32,UINT32",
        "timestamp,actual_q,output_int_register_0,robot_status_bits",
        &mut types,
    )
    .unwrap();
    let mut at = Vec::new();
    let total = offsets(&types, &mut at);
    assert_eq!(at, [0, 8, 56, 60]);
    assert_eq!(total, 64);

    let Ok(ServerPackage::Data { recipe_id, fields }) = decode_server(&bytes) else {
        panic!("not a data package");
    };
    assert_eq!(recipe_id, 1);
    assert_eq!(fields.len(), total);
    assert_eq!(field::f64_at(fields, at[0]), 1.5);
    assert_eq!(
        field::vec6_at(fields, at[1]),
        [0.0, 1.0, -1.0, 2.0, 0.5, -2.5]
    );
    assert_eq!(field::i32_at(fields, at[2]), -3);
    assert_eq!(field::u32_at(fields, at[3]), 2_147_483_649);

    // An input package: recipe 2, one INT32 = 7.
    client_case(
        &[0x00, 0x08, b'U', 0x02, 0x00, 0x00, 0x00, 0x07],
        &ClientPackage::Data {
            recipe_id: 2,
            fields: &[0x00, 0x00, 0x00, 0x07],
        },
    );
    // Recipe id alone, no fields.
    server_case(
        &[0x00, 0x04, b'U', 0x05],
        &ServerPackage::Data {
            recipe_id: 5,
            fields: &[],
        },
    );
    // Offsets of every type, added up by hand: 1+1+4+8+4+8+24+48+24 = 122 before the last.
    let total = offsets(&DataType::ALL, &mut at);
    assert_eq!(at, [0, 1, 2, 6, 14, 18, 26, 50, 98, 122]);
    assert_eq!(total, 146);
    assert_eq!(offsets(&[], &mut at), 0);
    assert!(at.is_empty());
}

/// `M` (v2): uint8 len, message, uint8 len, source, uint8 level — "hi" / "src" / 3.
#[test]
fn text_message_both_directions() {
    let bytes = [
        0x00, 0x0B, b'M', 0x02, b'h', b'i', 0x03, b's', b'r', b'c', 0x03,
    ];
    let text = Text {
        message: "hi",
        source: "src",
        level: 3,
    };
    client_case(&bytes, &ClientPackage::Text(text));
    server_case(&bytes, &ServerPackage::Text(text));
    let empty = Text {
        message: "",
        source: "",
        level: 0,
    };
    client_case(
        &[0x00, 0x06, b'M', 0x00, 0x00, 0x00],
        &ClientPackage::Text(empty),
    );
    server_case(
        &[0x00, 0x06, b'M', 0x00, 0x00, 0x00],
        &ServerPackage::Text(empty),
    );
}

/// The encoders refuse what the wire cannot carry and leave the buffer unchanged then.
#[test]
fn encoder_limits() {
    // A data package of exactly MAX_PACKAGE_LEN bytes: size 0x4000.
    let fields = vec![0xA5; MAX_PACKAGE_LEN - 4];
    let mut out = Vec::new();
    encode_server(
        &ServerPackage::Data {
            recipe_id: 9,
            fields: &fields,
        },
        &mut out,
    )
    .unwrap();
    assert_eq!(out.len(), MAX_PACKAGE_LEN);
    assert_eq!(&out[..4], &[0x40, 0x00, b'U', 0x09]);
    assert!(out[4..].iter().all(|b| *b == 0xA5));
    assert!(matches!(
        decode_server(&out),
        Ok(ServerPackage::Data { recipe_id: 9, .. })
    ));

    // One byte more: refused, buffer untouched.
    let fields = vec![0xA5; MAX_PACKAGE_LEN - 3];
    let mut out = vec![1, 2, 3];
    let pkg = ClientPackage::Data {
        recipe_id: 9,
        fields: &fields,
    };
    assert_eq!(
        encode_client(&pkg, &mut out),
        Err(EncodeError::TooLong(MAX_PACKAGE_LEN + 1))
    );
    assert_eq!(out, [1, 2, 3]);
    let names = "a".repeat(MAX_PACKAGE_LEN);
    assert!(matches!(
        encode_client(&ClientPackage::SetupInputs { names: &names }, &mut out),
        Err(EncodeError::TooLong(_))
    ));
    assert_eq!(out, [1, 2, 3]);

    // Text fields: 255 bytes fit in the uint8 length, 256 do not.
    let long = "x".repeat(255);
    let mut out = Vec::new();
    let text = Text {
        message: &long,
        source: "",
        level: 1,
    };
    encode_server(&ServerPackage::Text(text), &mut out).unwrap();
    assert_eq!(out.len(), 261);
    assert_eq!(&out[..4], &[0x01, 0x05, b'M', 0xFF]);
    assert_eq!(&out[259..], &[0x00, 0x01]);
    assert_eq!(decode_server(&out), Ok(ServerPackage::Text(text)));
    let longer = "x".repeat(256);
    for (message, source) in [(longer.as_str(), "s"), ("m", longer.as_str())] {
        let mut out = vec![7];
        let t = Text {
            message,
            source,
            level: 1,
        };
        assert_eq!(
            encode_server(&ServerPackage::Text(t), &mut out),
            Err(EncodeError::TextTooLong(256))
        );
        assert_eq!(
            encode_client(&ClientPackage::Text(t), &mut out),
            Err(EncodeError::TextTooLong(256))
        );
        assert_eq!(out, [7]);
    }
}

/// Several packages appended to one buffer are cut back out by `frame`, one by one.
#[test]
fn frame_cuts_consecutive_packages() {
    let stream = cat(&[
        &[0x00, 0x04, b'V', 0x01],
        &[0x00, 0x04, b'S', 0x01],
        &[
            0x00, 0x0B, b'M', 0x02, b'h', b'i', 0x03, b's', b'r', b'c', 0x03,
        ],
        &[0x00, 0x05, b'U', 0x01, 0xAB],
        &[0x00, 0x07], // the start of a fifth, incomplete
    ]);
    let mut rest = &stream[..];
    let mut cut = Vec::new();
    while let Some((t, payload, len)) = frame(rest).unwrap() {
        cut.push((t, payload.to_vec(), len));
        rest = &rest[len..];
    }
    assert_eq!(
        cut,
        [
            (b'V', vec![0x01], 4),
            (b'S', vec![0x01], 4),
            (
                b'M',
                vec![0x02, b'h', b'i', 0x03, b's', b'r', b'c', 0x03],
                11
            ),
            (b'U', vec![0x01, 0xAB], 5),
        ]
    );
    assert_eq!(rest, &[0x00, 0x07]);
}

// ---------------------------------------------------------------------------------------
// 2. Recipes: parse_list and split_names
// ---------------------------------------------------------------------------------------

/// NOT_FOUND / IN_USE / unknown types give the position and the name asked there.
#[test]
fn parse_list_errors_name_the_position() {
    let mut out = vec![DataType::Bool];
    let names = "timestamp,actual_q,no_such_var,actual_qd";
    for k in 0..4 {
        let mut types = ["DOUBLE", "VECTOR6D", "VECTOR6D", "VECTOR6D"];
        types[k] = "NOT_FOUND";
        let asked = names.split(',').nth(k).unwrap();
        assert_eq!(
            DataType::parse_list(&types.join(","), names, &mut out),
            Err(RecipeError::NotFound {
                index: k,
                name: asked.into()
            }),
            "NOT_FOUND at {k}"
        );
        types[k] = "IN_USE";
        assert_eq!(
            DataType::parse_list(&types.join(","), names, &mut out),
            Err(RecipeError::InUse {
                index: k,
                name: asked.into()
            }),
            "IN_USE at {k}"
        );
        types[k] = "FLOAT";
        assert_eq!(
            DataType::parse_list(&types.join(","), names, &mut out),
            Err(RecipeError::UnknownType {
                index: k,
                name: asked.into(),
                found: "FLOAT".into()
            }),
            "unknown type at {k}"
        );
    }
    // The first refusal wins.
    assert_eq!(
        DataType::parse_list("IN_USE,NOT_FOUND", "a,b", &mut out),
        Err(RecipeError::InUse {
            index: 0,
            name: "a".into()
        })
    );
    // Positions count non-empty names only (a trailing comma does not shift them).
    assert_eq!(
        DataType::parse_list("DOUBLE,NOT_FOUND,", "a,b,", &mut out),
        Err(RecipeError::NotFound {
            index: 1,
            name: "b".into()
        })
    );
    // More types than names: the name is empty rather than a panic.
    assert_eq!(
        DataType::parse_list("DOUBLE,NOT_FOUND", "a", &mut out),
        Err(RecipeError::NotFound {
            index: 1,
            name: String::new()
        })
    );
    // Type names are exact (case, no lowercase aliases).
    assert!(matches!(
        DataType::parse_list("double", "a", &mut out),
        Err(RecipeError::UnknownType { index: 0, .. })
    ));
}

/// Trailing commas (and blanks) in names and types are ignored; `out` is cleared first.
#[test]
fn parse_list_and_split_names_accept_trailing_commas() {
    assert_eq!(
        split_names("actual_q,timestamp,").collect::<Vec<_>>(),
        ["actual_q", "timestamp"]
    );
    assert_eq!(
        split_names(" actual_q , timestamp ,, ").collect::<Vec<_>>(),
        ["actual_q", "timestamp"]
    );
    assert_eq!(split_names("").count(), 0);
    assert_eq!(split_names(",").count(), 0);
    assert_eq!(split_names("timestamp").collect::<Vec<_>>(), ["timestamp"]);

    let mut out = vec![DataType::Bool, DataType::Uint8];
    DataType::parse_list("VECTOR6D,DOUBLE,", "actual_q,timestamp,", &mut out).unwrap();
    assert_eq!(out, [DataType::Vector6d, DataType::Double]);
    DataType::parse_list("VECTOR6D,DOUBLE", "actual_q,timestamp,", &mut out).unwrap();
    assert_eq!(out, [DataType::Vector6d, DataType::Double]);
    DataType::parse_list("VECTOR6D,DOUBLE,", "actual_q,timestamp", &mut out).unwrap();
    assert_eq!(out, [DataType::Vector6d, DataType::Double]);
    DataType::parse_list("", "", &mut out).unwrap();
    assert!(out.is_empty());

    let all = "BOOL,UINT8,UINT32,UINT64,INT32,DOUBLE,VECTOR3D,VECTOR6D,VECTOR6INT32,VECTOR6UINT32,";
    DataType::parse_list(all, "", &mut out).unwrap();
    assert_eq!(out, DataType::ALL);
}

// ---------------------------------------------------------------------------------------
// 3. Malformed packages
// ---------------------------------------------------------------------------------------

/// Hand-written valid packages of every type (client side, server side).
fn valid_packages() -> Vec<Vec<u8>> {
    vec![
        vec![0x00, 0x05, b'V', 0x00, 0x02],
        vec![0x00, 0x04, b'V', 0x01],
        vec![0x00, 0x03, b'v'],
        vec![
            0x00, 0x13, b'v', 0, 0, 0, 5, 0, 0, 0, 15, 0, 0, 0, 0, 0, 0, 0, 0,
        ],
        cat(&[
            &[0x00, 0x1D, b'O', 0x40, 0x7F, 0x40, 0, 0, 0, 0, 0],
            b"timestamp,actual_q",
        ]),
        cat(&[&[0x00, 0x13, b'O', 0x01], b"DOUBLE,VECTOR6D"]),
        cat(&[&[0x00, 0x18, b'I'], b"input_int_register_24"]),
        vec![0x00, 0x09, b'I', 0x02, b'I', b'N', b'T', b'3', b'2'],
        vec![0x00, 0x03, b'S'],
        vec![0x00, 0x04, b'S', 0x01],
        vec![0x00, 0x03, b'P'],
        vec![0x00, 0x04, b'P', 0x01],
        vec![0x00, 0x08, b'U', 0x02, 0x00, 0x00, 0x00, 0x07],
        vec![
            0x00, 0x0B, b'M', 0x02, b'h', b'i', 0x03, b's', b'r', b'c', 0x03,
        ],
    ]
}

/// The error `decode_client` gives (the test fails if it decodes).
fn client_err(bytes: &[u8]) -> DecodeError {
    decode_client(bytes).expect_err(&format!("decode_client({bytes:02X?}) must fail"))
}

/// The error `decode_server` gives.
fn server_err(bytes: &[u8]) -> DecodeError {
    decode_server(bytes).expect_err(&format!("decode_server({bytes:02X?}) must fail"))
}

/// The error `frame` gives.
fn frame_err(bytes: &[u8]) -> DecodeError {
    frame(bytes).expect_err(&format!("frame({bytes:02X?}) must fail"))
}

/// Every proper prefix of a valid package: `frame` waits (Ok(None)), decoders say Truncated.
#[test]
fn truncated_packages_wait_or_fail_without_panicking() {
    for pkg in valid_packages() {
        assert!(
            decode_client(&pkg).is_ok() || decode_server(&pkg).is_ok(),
            "{pkg:02X?} is valid in some direction"
        );
        for n in 0..pkg.len() {
            let prefix = &pkg[..n];
            assert_eq!(frame(prefix), Ok(None), "frame of {n} bytes of {pkg:02X?}");
            let size = if n < 2 { HEADER_LEN } else { pkg.len() };
            let want = DecodeError::Truncated { got: n, size };
            assert_eq!(client_err(prefix), want, "client, {n} bytes of {pkg:02X?}");
            assert_eq!(server_err(prefix), want, "server, {n} bytes of {pkg:02X?}");
        }
    }
}

/// A payload of the wrong length for its type is BadLength (with what was expected).
#[test]
fn wrong_payload_lengths_are_bad_length() {
    let bad = |kind: char, got: usize, expected: usize| DecodeError::BadLength {
        kind,
        got,
        expected,
    };
    // Controller → client.
    assert_eq!(server_err(&[0x00, 0x05, b'V', 0x01, 0x00]), bad('V', 2, 1));
    assert_eq!(server_err(&[0x00, 0x03, b'V']), bad('V', 0, 1));
    assert_eq!(server_err(&[0x00, 0x03, b'v']), bad('v', 0, 16));
    let mut v15 = vec![0x00, 0x12, b'v'];
    v15.extend_from_slice(&[0; 15]);
    assert_eq!(server_err(&v15), bad('v', 15, 16));
    let mut v17 = vec![0x00, 0x14, b'v'];
    v17.extend_from_slice(&[0; 17]);
    assert_eq!(server_err(&v17), bad('v', 17, 16));
    assert_eq!(server_err(&[0x00, 0x03, b'O']), bad('O', 0, 1));
    assert_eq!(server_err(&[0x00, 0x03, b'I']), bad('I', 0, 1));
    assert_eq!(server_err(&[0x00, 0x03, b'S']), bad('S', 0, 1));
    assert_eq!(server_err(&[0x00, 0x05, b'P', 0x01, 0x01]), bad('P', 2, 1));
    assert_eq!(server_err(&[0x00, 0x03, b'U']), bad('U', 0, 1));
    // Client → controller.
    assert_eq!(client_err(&[0x00, 0x04, b'V', 0x02]), bad('V', 1, 2));
    assert_eq!(
        client_err(&[0x00, 0x06, b'V', 0x00, 0x02, 0x00]),
        bad('V', 3, 2)
    );
    assert_eq!(client_err(&[0x00, 0x04, b'v', 0x00]), bad('v', 1, 0));
    assert_eq!(
        client_err(&[0x00, 0x0A, b'O', 0x40, 0x7F, 0x40, 0, 0, 0, 0]),
        bad('O', 7, 8)
    );
    assert_eq!(client_err(&[0x00, 0x04, b'S', 0x01]), bad('S', 1, 0));
    assert_eq!(client_err(&[0x00, 0x04, b'P', 0x00]), bad('P', 1, 0));
    assert_eq!(client_err(&[0x00, 0x03, b'U']), bad('U', 0, 1));
    // Text messages whose inner lengths do not add up, both directions.
    for m in [
        &[0x00, 0x03, b'M'][..],
        &[0x00, 0x04, b'M', 0x00],
        &[0x00, 0x05, b'M', 0x00, 0x00],
        &[0x00, 0x05, b'M', 0x02, b'h'],
        &[0x00, 0x07, b'M', 0x02, b'h', b'i', 0x03],
        &[0x00, 0x0A, b'M', 0x02, b'h', b'i', 0x03, b's', b'r', b'c'],
        &[
            0x00, 0x0C, b'M', 0x02, b'h', b'i', 0x03, b's', b'r', b'c', 0x03, 0x00,
        ],
        &[0x00, 0x06, b'M', 0xFF, 0x00, 0x00],
    ] {
        let c = client_err(m);
        assert!(
            matches!(c, DecodeError::BadLength { kind: 'M', .. }),
            "client {m:02X?}: {c:?}"
        );
        let s = server_err(m);
        assert!(
            matches!(s, DecodeError::BadLength { kind: 'M', .. }),
            "server {m:02X?}: {s:?}"
        );
    }
    // Bytes beyond the size field: a decoder takes exactly one package.
    assert_eq!(client_err(&[0x00, 0x03, b'S', 0xAA]), bad('S', 1, 0));
    assert_eq!(
        server_err(&[0x00, 0x04, b'S', 0x01, 0x00, 0x03, b'S']),
        bad('S', 4, 1)
    );
    // …while frame takes the first package and leaves the rest.
    assert_eq!(
        frame(&[0x00, 0x03, b'S', 0xAA]),
        Ok(Some((b'S', &[][..], 3)))
    );
}

/// A type byte that is not one of the protocol's is UnknownType, in both directions.
#[test]
fn unknown_type_bytes_are_rejected() {
    let known = b"VvOISPUM";
    for t in 0..=255u8 {
        let pkg = [0x00, 0x03, t];
        if known.contains(&t) {
            continue;
        }
        assert_eq!(client_err(&pkg), DecodeError::UnknownType(t), "{t}");
        assert_eq!(server_err(&pkg), DecodeError::UnknownType(t), "{t}");
        // frame does not judge the type: it only cuts.
        assert_eq!(frame(&pkg), Ok(Some((t, &[][..], 3))));
    }
    assert_eq!(
        server_err(&[0x00, 0x04, b'u', 0x01]),
        DecodeError::UnknownType(b'u')
    );
}

/// Size fields 0, 1, 2 are Undersize; MAX_PACKAGE_LEN + 1 and 65 535 are Oversize.
#[test]
fn size_field_out_of_range_is_rejected() {
    for size in 0..3u8 {
        let err = DecodeError::Undersize(usize::from(size));
        assert_eq!(frame_err(&[0x00, size]), err, "frame, size {size}, 2 bytes");
        for bytes in [&[0x00, size, b'V'][..], &[0x00, size, b'S', 0x01, 0x02]] {
            assert_eq!(frame_err(bytes), err);
            assert_eq!(client_err(bytes), err);
            assert_eq!(server_err(bytes), err);
        }
    }
    // 0x4001 = 16 385 = MAX_PACKAGE_LEN + 1, refused from the size field alone.
    let over = DecodeError::Oversize(16_385);
    assert_eq!(frame_err(&[0x40, 0x01]), over);
    assert_eq!(frame_err(&[0x40, 0x01, b'U']), over);
    assert_eq!(client_err(&[0x40, 0x01, b'U', 0x01]), over);
    let mut whole = vec![0xA5; 16_385];
    whole[..4].copy_from_slice(&[0x40, 0x01, b'U', 0x01]);
    assert_eq!(frame_err(&whole), over);
    assert_eq!(client_err(&whole), over);
    assert_eq!(server_err(&whole), over);
    // 0xFFFF = 65 535.
    let max = DecodeError::Oversize(65_535);
    assert_eq!(frame_err(&[0xFF, 0xFF]), max);
    assert_eq!(server_err(&[0xFF, 0xFF, b'M']), max);
    assert_eq!(client_err(&[0xFF, 0xFF, b'M']), max);
    // 0x4000 = MAX_PACKAGE_LEN itself is accepted.
    let mut at_max = vec![0x5A; 16_384];
    at_max[..4].copy_from_slice(&[0x40, 0x00, b'U', 0x03]);
    assert_eq!(frame(&at_max[..16_383]), Ok(None));
    assert_eq!(frame(&at_max), Ok(Some((b'U', &at_max[3..], 16_384))));
    assert!(matches!(
        decode_client(&at_max),
        Ok(ClientPackage::Data { recipe_id: 3, .. })
    ));
}

/// Names, types and text that are not UTF-8 are NotUtf8 (with the package type).
#[test]
fn invalid_utf8_is_not_utf8() {
    let e = DecodeError::NotUtf8;
    // O request: 500 Hz then a lone 0xFF.
    let o = [0x00, 0x0C, b'O', 0x40, 0x7F, 0x40, 0, 0, 0, 0, 0, 0xFF];
    assert_eq!(client_err(&o), e('O'));
    // I request: "a" then half of a 2-byte sequence.
    assert_eq!(client_err(&[0x00, 0x05, b'I', b'a', 0xC3]), e('I'));
    // O / I replies: a continuation byte without a lead.
    assert_eq!(server_err(&[0x00, 0x05, b'O', 0x01, 0xFF]), e('O'));
    assert_eq!(server_err(&[0x00, 0x05, b'I', 0x01, 0x80]), e('I'));
    // Text: bad message, then bad source, both directions.
    for m in [
        [0x00, 0x08, b'M', 0x01, 0xFF, 0x01, b's', 0x03],
        [0x00, 0x08, b'M', 0x01, b'a', 0x01, 0xFE, 0x03],
    ] {
        assert_eq!(client_err(&m), e('M'));
        assert_eq!(server_err(&m), e('M'));
    }
    // Valid multi-byte UTF-8 is fine: "é" = C3 A9.
    assert_eq!(
        decode_client(&[0x00, 0x05, b'I', 0xC3, 0xA9]),
        Ok(ClientPackage::SetupInputs { names: "é" })
    );
}

// ---------------------------------------------------------------------------------------
// 4. Reverse interface
// ---------------------------------------------------------------------------------------

/// encode(20, [0.1, -0.2, 0, 1.5, -3.14159, 1e-6], Speedj) is these 32 hand-computed bytes.
#[test]
#[allow(clippy::approx_constant)] // -3.14159 is the test's value, not an attempt at π
fn reverse_encode_matches_hand_written_bytes() {
    assert_eq!(MESSAGE_LEN, 32);
    assert_eq!(ControlMode::Speedj.code(), 2);
    assert_eq!(ControlMode::Idle.code(), 0);
    assert_eq!(ControlMode::Stopped.code(), -2);
    #[rustfmt::skip]
    let want: [u8; 32] = [
        0x00, 0x00, 0x00, 0x14, // timeout 20 ms
        0x00, 0x01, 0x86, 0xA0, //  0.1      →   100 000
        0xFF, 0xFC, 0xF2, 0xC0, // -0.2      →  -200 000
        0x00, 0x00, 0x00, 0x00, //  0.0      →         0
        0x00, 0x16, 0xE3, 0x60, //  1.5      → 1 500 000
        0xFF, 0xD0, 0x10, 0x2A, // -3.14159  → -3 141 590
        0x00, 0x00, 0x00, 0x01, //  0.000001 →         1
        0x00, 0x00, 0x00, 0x02, // SPEEDJ
    ];
    let got = reverse::encode(
        20,
        &[0.1, -0.2, 0.0, 1.5, -3.14159, 0.000_001],
        ControlMode::Speedj,
    );
    assert_eq!(got, want);

    #[rustfmt::skip]
    let idle: [u8; 32] = [
        0x00, 0x00, 0x03, 0xE8, // 1000 ms
        0, 0, 0, 0,  0, 0, 0, 0,  0, 0, 0, 0,  0, 0, 0, 0,  0, 0, 0, 0,  0, 0, 0, 0,
        0x00, 0x00, 0x00, 0x00, // IDLE
    ];
    assert_eq!(reverse::encode(1000, &[0.0; 6], ControlMode::Idle), idle);
    #[rustfmt::skip]
    let stop: [u8; 32] = [
        0x00, 0x00, 0x00, 0x08,
        0, 0, 0, 0,  0, 0, 0, 0,  0, 0, 0, 0,  0, 0, 0, 0,  0, 0, 0, 0,  0, 0, 0, 0,
        0xFF, 0xFF, 0xFF, 0xFE, // STOPPED = -2
    ];
    assert_eq!(reverse::encode(8, &[0.0; 6], ControlMode::Stopped), stop);
    // Round trip (in addition): the velocities come back at 1e-6 resolution.
    let c = reverse::decode(&got).unwrap();
    assert_eq!(c.timeout_ms, 20);
    assert_eq!(c.mode, ControlMode::Speedj);
    assert_eq!(c.qd, [0.1, -0.2, 0.0, 1.5, -3.14159, 0.000_001]);
}

/// Hand-written commands decode to their timeout, velocities (÷ 1e6) and mode (2, 0, −2).
#[test]
fn reverse_decode_of_hand_written_bytes() {
    #[rustfmt::skip]
    let stopped: [u8; 32] = [
        0x00, 0x00, 0x03, 0xE8, // 1000 ms
        0x00, 0x0F, 0x42, 0x40, //  1 000 000
        0xFF, 0xF0, 0xBD, 0xC0, // -1 000 000
        0x7F, 0xFF, 0xFF, 0xFF, //  i32::MAX
        0x80, 0x00, 0x00, 0x00, //  i32::MIN
        0x00, 0x00, 0x00, 0x00,
        0x00, 0x00, 0x00, 0x01,
        0xFF, 0xFF, 0xFF, 0xFE, // -2
    ];
    assert_eq!(
        reverse::decode(&stopped),
        Ok(Command {
            timeout_ms: 1000,
            qd: [1.0, -1.0, 2147.483647, -2147.483648, 0.0, 0.000_001],
            mode: ControlMode::Stopped,
        })
    );
    #[rustfmt::skip]
    let idle: [u8; 32] = [
        0x00, 0x00, 0x00, 0x08,
        0, 0, 0, 0,  0, 0, 0, 0,  0, 0, 0, 0,  0, 0, 0, 0,  0, 0, 0, 0,  0, 0, 0, 0,
        0x00, 0x00, 0x00, 0x00,
    ];
    assert_eq!(
        reverse::decode(&idle),
        Ok(Command {
            timeout_ms: 8,
            qd: [0.0; 6],
            mode: ControlMode::Idle,
        })
    );
    #[rustfmt::skip]
    let speedj: [u8; 32] = [
        0x7F, 0xFF, 0xFF, 0xFF, // i32::MAX ms
        0x00, 0x07, 0xA1, 0x20, //  0.5
        0, 0, 0, 0,  0, 0, 0, 0,  0, 0, 0, 0,  0, 0, 0, 0,
        0xFF, 0xF8, 0x5E, 0xE0, // -0.5
        0x00, 0x00, 0x00, 0x02,
    ];
    assert_eq!(
        reverse::decode(&speedj),
        Ok(Command {
            timeout_ms: i32::MAX,
            qd: [0.5, 0.0, 0.0, 0.0, 0.0, -0.5],
            mode: ControlMode::Speedj,
        })
    );
}

/// Unknown modes and non-positive timeouts are refused by the decoder.
#[test]
fn reverse_decode_rejects_bad_mode_and_timeout() {
    let cmd = |timeout: [u8; 4], mode: [u8; 4]| {
        let mut b = [0u8; 32];
        b[..4].copy_from_slice(&timeout);
        b[28..].copy_from_slice(&mode);
        b
    };
    let ms20 = [0x00, 0x00, 0x00, 0x14];
    assert_eq!(
        reverse::decode(&cmd(ms20, [0x00, 0x00, 0x00, 0x07])),
        Err(CommandError::UnknownMode(7))
    );
    for (bytes, m) in [
        ([0x00, 0x00, 0x00, 0x01], 1),
        ([0xFF, 0xFF, 0xFF, 0xFF], -1),
        ([0x00, 0x00, 0x00, 0x03], 3),
        ([0x80, 0x00, 0x00, 0x00], i32::MIN),
        ([0x02, 0x00, 0x00, 0x00], 0x0200_0000), // 2 in the wrong byte order
    ] {
        assert_eq!(
            reverse::decode(&cmd(ms20, bytes)),
            Err(CommandError::UnknownMode(m))
        );
        assert_eq!(ControlMode::from_code(m), None);
    }
    let speedj = [0x00, 0x00, 0x00, 0x02];
    assert_eq!(
        reverse::decode(&cmd([0, 0, 0, 0], speedj)),
        Err(CommandError::BadTimeout(0))
    );
    assert_eq!(
        reverse::decode(&cmd([0xFF, 0xFF, 0xFF, 0xFF], speedj)),
        Err(CommandError::BadTimeout(-1))
    );
    assert_eq!(
        reverse::decode(&cmd([0x80, 0x00, 0x00, 0x00], [0xFF, 0xFF, 0xFF, 0xFE])),
        Err(CommandError::BadTimeout(i32::MIN))
    );
    // Both wrong: the mode is reported.
    assert_eq!(
        reverse::decode(&cmd([0, 0, 0, 0], [0, 0, 0, 7])),
        Err(CommandError::UnknownMode(7))
    );
    // The encoder does not check the timeout: it writes what it is given (the driver's
    // backend owns that check), so such bytes are produced and then refused by decode.
    let zero = reverse::encode(0, &[0.0; 6], ControlMode::Speedj);
    assert_eq!(&zero[..4], &[0, 0, 0, 0]);
    assert_eq!(reverse::decode(&zero), Err(CommandError::BadTimeout(0)));
    let neg = reverse::encode(-5, &[0.0; 6], ControlMode::Idle);
    assert_eq!(&neg[..4], &[0xFF, 0xFF, 0xFF, 0xFB]);
    assert_eq!(reverse::decode(&neg), Err(CommandError::BadTimeout(-5)));
}

/// The encoder sends NaN as 0, saturates beyond ±2147.483647 rad/s and rounds to nearest.
#[test]
fn reverse_encode_nan_saturation_and_rounding() {
    let words = |b: &[u8; 32]| -> Vec<[u8; 4]> {
        b[4..28]
            .chunks(4)
            .map(|c| [c[0], c[1], c[2], c[3]])
            .collect()
    };
    let got = reverse::encode(
        20,
        &[
            f64::NAN,
            1e10,
            -1e10,
            f64::INFINITY,
            f64::NEG_INFINITY,
            -f64::NAN,
        ],
        ControlMode::Speedj,
    );
    assert_eq!(
        words(&got),
        [
            [0x00, 0x00, 0x00, 0x00], // NaN → 0
            [0x7F, 0xFF, 0xFF, 0xFF], // 1e10 rad/s → i32::MAX
            [0x80, 0x00, 0x00, 0x00], // -1e10 → i32::MIN
            [0x7F, 0xFF, 0xFF, 0xFF], // +inf → i32::MAX
            [0x80, 0x00, 0x00, 0x00], // -inf → i32::MIN
            [0x00, 0x00, 0x00, 0x00], // -NaN → 0
        ]
    );
    let got = reverse::encode(
        20,
        &[
            2147.483647,
            2147.4836475,
            -2147.483648,
            -2147.4836485,
            0.000_000_4,
            -0.000_000_6,
        ],
        ControlMode::Speedj,
    );
    assert_eq!(
        words(&got),
        [
            [0x7F, 0xFF, 0xFF, 0xFF], // exactly i32::MAX / 1e6
            [0x7F, 0xFF, 0xFF, 0xFF], // rounds to 2^31: saturates
            [0x80, 0x00, 0x00, 0x00], // exactly i32::MIN / 1e6
            [0x80, 0x00, 0x00, 0x00], // below: saturates
            [0x00, 0x00, 0x00, 0x00], // 0.4 µrad/s rounds to 0
            [0xFF, 0xFF, 0xFF, 0xFF], // -0.6 µrad/s rounds to -1
        ]
    );
}

/// Every quantised command survives encode → decode (round trip, in addition).
#[test]
fn reverse_round_trip() {
    let mut rng = ChaCha8Rng::seed_from_u64(0x0052_4556);
    let modes = [ControlMode::Speedj, ControlMode::Idle, ControlMode::Stopped];
    for _ in 0..10_000 {
        let timeout = rng.random_range(1..=i32::MAX);
        let ints: [i32; 6] = std::array::from_fn(|_| rng.random());
        let qd = ints.map(|i| f64::from(i) / 1e6);
        let mode = modes[rng.random_range(0..3)];
        let b = reverse::encode(timeout, &qd, mode);
        for (j, i) in ints.iter().enumerate() {
            assert_eq!(&b[4 + 4 * j..8 + 4 * j], &i.to_be_bytes());
        }
        assert_eq!(
            reverse::decode(&b),
            Ok(Command {
                timeout_ms: timeout,
                qd,
                mode
            })
        );
    }
}

// ---------------------------------------------------------------------------------------
// 5. Control script
// ---------------------------------------------------------------------------------------

fn params() -> ScriptParams {
    ScriptParams {
        host: "192.168.56.1".into(),
        port: 50_002,
        accel_rad_s2: 4.0,
        stop_accel_rad_s2: 3.000_000_000_000_000_4,
        first_timeout_s: 0.1,
    }
}

/// render → parse gives the same parameters back, bit for bit.
#[test]
fn script_render_parse_round_trip() {
    for p in [
        params(),
        ScriptParams {
            host: "ur-sim.local".into(),
            port: 1,
            accel_rad_s2: 1e-7,
            stop_accel_rad_s2: 123_456.789,
            first_timeout_s: 65_535.5,
        },
        ScriptParams {
            host: "::1".into(),
            port: u16::MAX,
            accel_rad_s2: f64::MIN_POSITIVE,
            stop_accel_rad_s2: f64::MAX,
            first_timeout_s: 1.0,
        },
    ] {
        let s = p.render();
        assert_eq!(ScriptParams::parse(&s), Ok(p.clone()), "{s}");
        // The same with Windows line ends (a script saved on a teach pendant's PC).
        let crlf = s.replace('\n', "\r\n");
        assert_eq!(ScriptParams::parse(&crlf), Ok(p));
    }
}

/// The script has the pieces the robot side needs: the socket read, speedj, stopj, host/port.
#[test]
fn script_contains_the_protocol_pieces() {
    let s = params().render();
    for needle in [
        "socket_read_binary_integer(8",
        "speedj(",
        "stopj(",
        "DAPF_HOST = \"192.168.56.1\"",
        "DAPF_PORT = 50002",
        "socket_open(DAPF_HOST, DAPF_PORT",
        SOCKET_NAME,
        // The reverse interface's layout as URScript reads it: msg[0] is the count read,
        // msg[1] the timeout in ms, msg[2..7] the velocities ÷ 1e6, msg[8] the mode.
        "msg[0] != 8",
        "wait_s = msg[1] / 1000.0",
        "mode = msg[8]",
        "msg[2] / 1000000.0",
        "msg[7] / 1000000.0",
        "if mode == 2:",
        "elif mode == 0:",
    ] {
        assert!(s.contains(needle), "script lacks {needle:?}:\n{s}");
    }
    assert!(s.lines().any(|l| l.trim() == MARKER));
    assert_eq!(s.lines().last(), Some("dapf_control()"));
    // Every `def`, `if`, `while` block is closed: `end`s balance the openers.
    let opens = s
        .lines()
        .map(str::trim)
        .filter(|l| l.starts_with("def ") || l.starts_with("if ") || l.starts_with("while "))
        .count();
    let ends = s.lines().filter(|l| l.trim() == "end").count();
    assert_eq!(opens, ends, "{s}");
}

/// A text without the marker line is NotDapf.
#[test]
fn script_without_marker_is_not_dapf() {
    assert_eq!(ScriptParams::parse(""), Err(ScriptError::NotDapf));
    assert_eq!(
        ScriptParams::parse("def main():\n  DAPF_HOST = \"h\"\n  DAPF_PORT = 1\nend\n"),
        Err(ScriptError::NotDapf)
    );
    let renamed = params().render().replace(MARKER, "def other_control():");
    assert_eq!(ScriptParams::parse(&renamed), Err(ScriptError::NotDapf));
    // The marker must be a line of its own, not part of a comment.
    let commented = params().render().replace(MARKER, &format!("# {MARKER}"));
    assert_eq!(ScriptParams::parse(&commented), Err(ScriptError::NotDapf));
}

/// A missing or garbage constant is ScriptError::Constant naming that constant.
#[test]
fn script_bad_constants_are_named() {
    let s = params().render();
    let line = |name: &str| {
        s.lines()
            .find(|l| l.trim_start().starts_with(&format!("{name} =")))
            .unwrap_or_else(|| panic!("no {name} line"))
            .to_owned()
    };
    let names = [
        "DAPF_HOST",
        "DAPF_PORT",
        "DAPF_ACCEL",
        "DAPF_STOP_ACCEL",
        "DAPF_FIRST_TIMEOUT",
    ];
    for name in names {
        let l = line(name);
        let missing = s.replace(&format!("{l}\n"), "");
        assert_ne!(missing, s);
        assert_eq!(
            ScriptParams::parse(&missing),
            Err(ScriptError::Constant(name)),
            "{name} missing"
        );
        let garbage: &[&str] = match name {
            "DAPF_HOST" => &["192.168.56.1", "\"\"", "\"unterminated", ""],
            "DAPF_PORT" => &["abc", "0", "65536", "-1", "50002.0", ""],
            _ => &["abc", "0.0", "-1.0", "nan", "inf", "1.0.0", ""],
        };
        for g in garbage {
            let bad = s.replace(&l, &format!("  {name} = {g}"));
            assert_eq!(
                ScriptParams::parse(&bad),
                Err(ScriptError::Constant(name)),
                "{name} = {g}"
            );
        }
    }
}

// ---------------------------------------------------------------------------------------
// 6. Property test: random and mutated packages
// ---------------------------------------------------------------------------------------

/// Real output names, to build plausible recipes.
const NAMES: [&str; 8] = [
    "timestamp",
    "actual_q",
    "actual_qd",
    "robot_mode",
    "safety_mode",
    "runtime_state",
    "speed_scaling",
    "output_int_register_0",
];

/// Random text of at most `max` bytes: ASCII, commas, blanks, multi-byte characters.
fn rand_text(rng: &mut ChaCha8Rng, max: usize) -> String {
    const POOL: [char; 12] = [
        'a', 'Z', '_', '0', ',', ' ', 'é', '→', '😀', '\0', '\n', 'Ω',
    ];
    let target = rng.random_range(0..=max);
    let mut s = String::new();
    loop {
        let c = POOL[rng.random_range(0..POOL.len())];
        if s.len() + c.len_utf8() > target {
            return s;
        }
        s.push(c);
    }
}

fn rand_names(rng: &mut ChaCha8Rng) -> String {
    if rng.random_bool(0.5) {
        return rand_text(rng, 80);
    }
    let n = rng.random_range(0..6);
    let mut s = (0..n)
        .map(|_| NAMES[rng.random_range(0..NAMES.len())])
        .collect::<Vec<_>>()
        .join(",");
    if rng.random_bool(0.3) {
        s.push(',');
    }
    s
}

fn rand_types(rng: &mut ChaCha8Rng) -> String {
    if rng.random_bool(0.3) {
        return rand_text(rng, 80);
    }
    let n = rng.random_range(0..6);
    (0..n)
        .map(|_| match rng.random_range(0..12) {
            10 => "NOT_FOUND",
            11 => "IN_USE",
            i => DataType::ALL[i].name(),
        })
        .collect::<Vec<_>>()
        .join(",")
}

fn rand_fields(rng: &mut ChaCha8Rng) -> Vec<u8> {
    let n = if rng.random_bool(0.01) {
        rng.random_range(0..=MAX_PACKAGE_LEN - 4)
    } else {
        rng.random_range(0..120)
    };
    let mut f = vec![0; n];
    rng.fill_bytes(&mut f);
    f
}

/// Appends a random valid client package (the encoder builds these inputs; the checks
/// compare the decoders with them, and the hand-written tests above pin the encoder).
fn push_client(rng: &mut ChaCha8Rng, out: &mut Vec<u8>) {
    let (a, b) = (rand_names(rng), rand_text(rng, 255));
    let fields = rand_fields(rng);
    let pkg = match rng.random_range(0..8) {
        0 => ClientPackage::RequestProtocolVersion {
            version: rng.random(),
        },
        1 => ClientPackage::GetControllerVersion,
        2 => ClientPackage::SetupOutputs {
            frequency: if rng.random_bool(0.5) {
                f64::from_bits(rng.random())
            } else {
                f64::from(rng.random_range(1..=500))
            },
            names: &a,
        },
        3 => ClientPackage::SetupInputs { names: &a },
        4 => ClientPackage::Start,
        5 => ClientPackage::Pause,
        6 => ClientPackage::Data {
            recipe_id: rng.random(),
            fields: &fields,
        },
        _ => ClientPackage::Text(Text {
            message: &b,
            source: &a[..a.floor_char_boundary_compat(255)],
            level: rng.random(),
        }),
    };
    encode_client(&pkg, out).unwrap();
}

/// Appends a random valid controller package.
fn push_server(rng: &mut ChaCha8Rng, out: &mut Vec<u8>) {
    let (a, b) = (rand_types(rng), rand_text(rng, 255));
    let fields = rand_fields(rng);
    let pkg = match rng.random_range(0..8) {
        0 => ServerPackage::ProtocolVersion {
            accepted: rng.random(),
        },
        1 => ServerPackage::ControllerVersion {
            major: rng.random(),
            minor: rng.random(),
            bugfix: rng.random(),
            build: rng.random(),
        },
        2 => ServerPackage::OutputSetup {
            recipe_id: rng.random(),
            types: &a,
        },
        3 => ServerPackage::InputSetup {
            recipe_id: rng.random(),
            types: &a,
        },
        4 => ServerPackage::Started {
            accepted: rng.random(),
        },
        5 => ServerPackage::Paused {
            accepted: rng.random(),
        },
        6 => ServerPackage::Data {
            recipe_id: rng.random(),
            fields: &fields,
        },
        _ => ServerPackage::Text(Text {
            message: &b,
            source: &a[..a.floor_char_boundary_compat(255)],
            level: rng.random(),
        }),
    };
    encode_server(&pkg, out).unwrap();
}

/// `str::floor_char_boundary` is unstable; the same for this test's needs.
trait FloorCharBoundary {
    fn floor_char_boundary_compat(&self, i: usize) -> usize;
}

impl FloorCharBoundary for str {
    fn floor_char_boundary_compat(&self, i: usize) -> usize {
        (0..=i.min(self.len()))
            .rev()
            .find(|&k| self.is_char_boundary(k))
            .unwrap_or(0)
    }
}

/// Mutates a valid package in one or more of the ways a broken stream would.
fn mutate(rng: &mut ChaCha8Rng, buf: &mut Vec<u8>) {
    for _ in 0..rng.random_range(1..=3) {
        match rng.random_range(0..9) {
            // Flip a bit.
            0 | 1 => {
                if !buf.is_empty() {
                    let i = rng.random_range(0..buf.len());
                    buf[i] ^= 1 << rng.random_range(0..8);
                }
            }
            // Overwrite a byte.
            2 => {
                if !buf.is_empty() {
                    let i = rng.random_range(0..buf.len());
                    buf[i] = rng.random();
                }
            }
            // Truncate.
            3 => {
                let n = rng.random_range(0..=buf.len());
                buf.truncate(n);
            }
            // A new size field: near the real one, tiny, just over the limit, or random.
            4 => {
                if buf.len() >= 2 {
                    let len = buf.len() as i64;
                    let size = match rng.random_range(0..4) {
                        0 => len + rng.random_range(-3..=3),
                        1 => rng.random_range(0..3),
                        2 => MAX_PACKAGE_LEN as i64 + rng.random_range(0..3),
                        _ => i64::from(rng.random::<u16>()),
                    };
                    let size = size.clamp(0, 65_535) as u16;
                    buf[..2].copy_from_slice(&size.to_be_bytes());
                }
            }
            // Append garbage, keeping (or not) the size field.
            5 => {
                let n = rng.random_range(1..32);
                for _ in 0..n {
                    buf.push(rng.random());
                }
                if rng.random_bool(0.5) && buf.len() <= 65_535 && buf.len() >= 2 {
                    let size = buf.len() as u16;
                    buf[..2].copy_from_slice(&size.to_be_bytes());
                }
            }
            // Another type byte, often a valid one.
            6 => {
                if buf.len() >= 3 {
                    buf[2] = if rng.random_bool(0.7) {
                        b"VvOISPUM"[rng.random_range(0..8)]
                    } else {
                        rng.random()
                    };
                }
            }
            // Change a text length byte / the payload's first byte.
            7 => {
                if buf.len() >= 4 {
                    buf[3] = buf[3].wrapping_add(rng.random_range(1..4));
                }
            }
            // Drop a byte from the middle and fix the size field.
            _ => {
                if buf.len() > 3 {
                    let i = rng.random_range(3..buf.len());
                    buf.remove(i);
                    let size = buf.len() as u16;
                    buf[..2].copy_from_slice(&size.to_be_bytes());
                }
            }
        }
    }
}

#[derive(Default)]
struct Stats {
    cases: usize,
    framed: usize,
    client_ok: usize,
    server_ok: usize,
}

/// The invariants for any input bytes.
fn check(buf: &[u8], stats: &mut Stats, scratch: &mut Vec<u8>) {
    let size = (buf.len() >= 2).then(|| usize::from(u16::from_be_bytes([buf[0], buf[1]])));
    let size_ok = size.is_some_and(|s| (HEADER_LEN..=MAX_PACKAGE_LEN).contains(&s));
    match frame(buf) {
        Ok(Some((t, payload, len))) => {
            assert!(size_ok, "framed with a size field out of range");
            assert_eq!(Some(len), size);
            assert!(
                len <= buf.len(),
                "len {len} beyond the buffer's {}",
                buf.len()
            );
            assert_eq!(t, buf[2]);
            assert_eq!(payload, &buf[HEADER_LEN..len]);
            stats.framed += 1;
        }
        Ok(None) => assert!(
            buf.len() < 2 || (size_ok && buf.len() < size.unwrap()),
            "Ok(None) for a complete or invalid header"
        ),
        Err(DecodeError::Undersize(s)) => assert!(Some(s) == size && s < HEADER_LEN),
        Err(DecodeError::Oversize(s)) => assert!(Some(s) == size && s > MAX_PACKAGE_LEN),
        Err(e) => panic!("frame gave {e:?}"),
    }
    let size_error_if_needed = |r: &DecodeError| {
        if size.is_some() && !size_ok {
            assert!(
                matches!(r, DecodeError::Undersize(_) | DecodeError::Oversize(_)),
                "bad size field, decoder gave {r:?}"
            );
        }
    };
    match decode_client(buf) {
        Ok(pkg) => {
            assert!(
                size_ok && size == Some(buf.len()),
                "decoded with a bad size field"
            );
            scratch.clear();
            encode_client(&pkg, scratch).expect("a decoded client package re-encodes");
            assert_eq!(scratch, buf, "client package {pkg:?} is not canonical");
            stats.client_ok += 1;
        }
        Err(e) => size_error_if_needed(&e),
    }
    match decode_server(buf) {
        Ok(pkg) => {
            assert!(
                size_ok && size == Some(buf.len()),
                "decoded with a bad size field"
            );
            scratch.clear();
            encode_server(&pkg, scratch).expect("a decoded controller package re-encodes");
            assert_eq!(scratch, buf, "controller package {pkg:?} is not canonical");
            stats.server_ok += 1;
        }
        Err(e) => size_error_if_needed(&e),
    }
    stats.cases += 1;
}

fn check_reporting(buf: &[u8], stats: &mut Stats, scratch: &mut Vec<u8>) {
    if catch_unwind(AssertUnwindSafe(|| check(buf, stats, scratch))).is_err() {
        let shown = &buf[..buf.len().min(96)];
        panic!(
            "case {} failed on {} bytes: {shown:02X?}{}",
            stats.cases,
            buf.len(),
            if buf.len() > 96 { " …" } else { "" }
        );
    }
}

/// ≥ 100 000 random/mutated packages: no panic, decodes are canonical, bad sizes refused.
#[test]
fn property_random_and_mutated_packages() {
    let mut rng = ChaCha8Rng::seed_from_u64(0x5254_4445_5632); // "RTDEV2"
    let mut stats = Stats::default();
    let mut scratch = Vec::new();
    let mut buf = Vec::new();
    let mut valid_client = 0;
    let mut valid_server = 0;
    while stats.cases < 200_000 {
        buf.clear();
        match rng.random_range(0..100) {
            // Random bytes, short.
            0..=19 => {
                buf.resize(rng.random_range(0..64), 0);
                rng.fill_bytes(&mut buf);
            }
            // Random bytes with a consistent size field and a valid type byte.
            20..=29 => {
                buf.resize(rng.random_range(3..64), 0);
                rng.fill_bytes(&mut buf);
                let size = buf.len() as u16;
                buf[..2].copy_from_slice(&size.to_be_bytes());
                buf[2] = b"VvOISPUM"[rng.random_range(0..8)];
            }
            // Random bytes, long (up to 20 000, past MAX_PACKAGE_LEN).
            30..=31 => {
                buf.resize(rng.random_range(64..=20_000), 0);
                rng.fill_bytes(&mut buf);
                if rng.random_bool(0.5) {
                    let size = buf.len().min(65_535) as u16;
                    buf[..2].copy_from_slice(&size.to_be_bytes());
                }
            }
            // Valid packages, unchanged: they must decode in their direction.
            32..=45 => {
                let client = rng.random_bool(0.5);
                if client {
                    push_client(&mut rng, &mut buf);
                } else {
                    push_server(&mut rng, &mut buf);
                }
                let ok = if client {
                    decode_client(&buf).is_ok()
                } else {
                    decode_server(&buf).is_ok()
                };
                assert!(ok, "valid package {buf:02X?} does not decode");
                if client {
                    valid_client += 1;
                } else {
                    valid_server += 1;
                }
            }
            // Mutations of valid packages.
            _ => {
                if rng.random_bool(0.5) {
                    push_client(&mut rng, &mut buf);
                } else {
                    push_server(&mut rng, &mut buf);
                }
                mutate(&mut rng, &mut buf);
            }
        }
        check_reporting(&buf, &mut stats, &mut scratch);
    }
    eprintln!(
        "protocol property: {} cases checked ({} framed, {} decoded as client, {} as \
         controller packages; {} + {} unmutated valid)",
        stats.cases, stats.framed, stats.client_ok, stats.server_ok, valid_client, valid_server
    );
    assert!(stats.cases >= 100_000);
    // The success paths were exercised, not only the rejections.
    assert!(stats.client_ok > 20_000 && stats.server_ok > 20_000);
}

/// A long stream cut by repeated frame() calls: no panic, no length past the buffer, and
/// whole packages (delivered in random chunks) come back out exactly.
#[test]
fn property_stream_framing() {
    let mut rng = ChaCha8Rng::seed_from_u64(0x0053_5452_4541_4D00);

    // (a) Valid packages only, read in random chunk sizes like a socket: the cut-out
    // packages are exactly those sent, in order.
    let mut stream = Vec::new();
    let mut bounds = Vec::new();
    while stream.len() < 4_000_000 {
        let start = stream.len();
        if rng.random_bool(0.5) {
            push_client(&mut rng, &mut stream);
        } else {
            push_server(&mut rng, &mut stream);
        }
        bounds.push(start..stream.len());
    }
    let mut rx: Vec<u8> = Vec::new();
    let mut fed = 0;
    let mut got = 0;
    while fed < stream.len() {
        let n = rng.random_range(1..=2_000).min(stream.len() - fed);
        rx.extend_from_slice(&stream[fed..fed + n]);
        fed += n;
        let mut used = 0;
        while let Some((t, payload, len)) = frame(&rx[used..]).expect("a valid stream") {
            assert!(len <= rx.len() - used);
            let want = &stream[bounds[got].clone()];
            assert_eq!(len, want.len(), "package {got}");
            assert_eq!(t, want[2]);
            assert_eq!(payload, &want[3..]);
            got += 1;
            used += len;
        }
        rx.drain(..used);
    }
    assert_eq!(got, bounds.len());
    assert!(rx.is_empty());

    // (b) Valid packages with garbage between them, cut from the front; on a size-field
    // error skip one byte (a resync attempt): never a panic, never a length past the end.
    let mut stream = Vec::new();
    while stream.len() < 2_000_000 {
        match rng.random_range(0..10) {
            0 => {
                let n = rng.random_range(1..40);
                for _ in 0..n {
                    stream.push(rng.random());
                }
            }
            1 => {
                let start = stream.len();
                push_server(&mut rng, &mut stream);
                let mut tail = stream.split_off(start);
                mutate(&mut rng, &mut tail);
                stream.extend_from_slice(&tail);
            }
            2..=5 => push_client(&mut rng, &mut stream),
            _ => push_server(&mut rng, &mut stream),
        }
    }
    let (mut pos, mut packages, mut resyncs) = (0, 0usize, 0usize);
    loop {
        let rest = &stream[pos..];
        match frame(rest) {
            Ok(Some((t, payload, len))) => {
                assert!(
                    (HEADER_LEN..=rest.len()).contains(&len),
                    "len {len} of {}",
                    rest.len()
                );
                assert_eq!(t, rest[2]);
                assert_eq!(payload.len(), len - HEADER_LEN);
                // Whatever was cut decodes or fails cleanly.
                let _ = decode_client(&rest[..len]);
                let _ = decode_server(&rest[..len]);
                pos += len;
                packages += 1;
            }
            Ok(None) => break,
            Err(_) => {
                pos += 1;
                resyncs += 1;
            }
        }
    }
    assert!(stream.len() - pos < MAX_PACKAGE_LEN);

    // (c) Pure random bytes.
    let mut noise = vec![0u8; 1_000_000];
    rng.fill_bytes(&mut noise);
    let (mut npos, mut ncut) = (0, 0usize);
    loop {
        match frame(&noise[npos..]) {
            Ok(Some((_, _, len))) => {
                assert!((HEADER_LEN..=noise.len() - npos).contains(&len));
                npos += len;
                ncut += 1;
            }
            Ok(None) => break,
            Err(_) => npos += 1,
        }
    }
    eprintln!(
        "protocol stream: {} packages re-framed from {} bytes in random chunks; \
         {packages} packages and {resyncs} resyncs in {} bytes with garbage; \
         {ncut} cuts in {} bytes of noise",
        got,
        fed,
        stream.len(),
        noise.len()
    );
}
