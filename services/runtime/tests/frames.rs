//! The latest-frame reader over a real iceoryx2 frame service: zero-copy frames arrive
//! whole, an invalid frame is dropped and counted while the last valid one stays held, and
//! the held frame does not block the publisher.

use dapf_ipc_types::services::{create_frame_publisher, open_depth_service};
use dapf_ipc_types::{CameraIntrinsics, FrameEncoding, FrameHeader, Pose, SampleHeader};
use dapf_runtime::{remove_instance_segment, LatestFrameReader, Trust};
use dapf_testkit::IsolatedIox;
use iceoryx2::port::update_connections::UpdateConnections;

const W: u32 = 64;
const H: u32 = 48;

fn header(seq: u64, fx: f64) -> FrameHeader {
    FrameHeader {
        header: SampleHeader::origin(seq, 1_000 + seq),
        intrinsics: CameraIntrinsics {
            fx,
            fy: 60.0,
            cx: 32.0,
            cy: 24.0,
            width: W,
            height: H,
        },
        camera_pose: Pose {
            position: [0.0, -2.0, 1.0],
            rotation: [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]],
        },
        depth_scale_m: 0.001,
        encoding: FrameEncoding::Depth16.into(),
        reserved: 0,
    }
}

#[test]
fn the_newest_valid_frame_is_held_and_invalid_ones_are_counted() {
    let iox = IsolatedIox::new("frames");
    let node = iox.node();
    let name = "scene/obstacles";
    let service = open_depth_service(&node, name).unwrap();
    let publisher = create_frame_publisher(&service, W, H).unwrap();
    let mut reader = LatestFrameReader::<u16>::new(&node, name, Trust::Any).unwrap();
    let _ = publisher.update_connections();
    let send = |seq: u64, fx: f64| {
        let mut frame = publisher.loan_slice_uninit((W * H) as usize).unwrap();
        *frame.user_header_mut() = header(seq, fx);
        frame
            .write_from_fn(|i| (i as u16).wrapping_mul(7).wrapping_add(seq as u16))
            .send()
            .unwrap();
    };
    assert!(!reader.poll());
    assert!(reader.latest().is_none());

    send(1, 60.0);
    assert!(reader.poll());
    let (h, px) = reader.latest().unwrap();
    assert_eq!(h.header.seq, 1);
    assert_eq!(px.len(), (W * H) as usize);
    assert!(px
        .iter()
        .enumerate()
        .all(|(i, v)| *v == (i as u16).wrapping_mul(7).wrapping_add(1)));

    // An invalid frame (negative focal length) is rejected; frame 1 stays.
    send(2, -1.0);
    assert!(!reader.poll());
    assert_eq!(reader.rejected(), 1);
    assert_eq!(reader.latest().unwrap().0.header.seq, 1);

    // While frame 1 is held, the publisher can keep sending: the reader moves on.
    for seq in 3..10 {
        send(seq, 60.0);
        assert!(reader.poll());
        assert_eq!(reader.latest().unwrap().0.header.seq, seq);
    }
    assert!(!reader.poll(), "nothing new");
    assert_eq!(
        reader.latest().unwrap().1[5],
        5u16.wrapping_mul(7).wrapping_add(9)
    );
    drop((reader, publisher, service, node));
    assert!(
        remove_instance_segment(&iox.config),
        "nothing of the instance is left"
    );
}
