//! After the first frame (which builds the renderer for the camera), `step` makes no Rust
//! heap allocation in any mode. OpenCV's own C++ allocations are not seen by this counter;
//! see the crate docs and the bench notes for them.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use common::*;
use dapf_scene::Renderer;
use dapf_segmentation::{
    HsvRange, Mode, SegmentInput, SegmentOutput, SegmentationConfig, Segmenter,
};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn step_makes_no_rust_allocation_after_the_first_frame() {
    let camera = camera();
    let mut renderer = Renderer::new(&camera);
    let robot = robot(&Q, GREEN);
    let mut scene = static_scene();
    scene.extend_from_slice(&robot);
    scene.push(sphere(SPHERE_AT));
    scene.push(person());
    let frame = render(&mut renderer, &scene);
    let mut obstacles = vec![0u16; N];
    let mut workpieces = vec![0u16; N];
    for mode in [Mode::Hsv, Mode::Background, Mode::HsvBackground] {
        let mut config = SegmentationConfig {
            mode,
            ..SegmentationConfig::default()
        };
        config.background.warmup_frames = 2;
        config.hsv.workpiece = Some(HsvRange {
            lower: [100, 150, 100],
            upper: [125, 255, 255],
        });
        let mut seg = Segmenter::new(&config, W as u32, H as u32).unwrap();
        let input = SegmentInput {
            camera: &camera,
            depth: &frame.depth,
            color: Some(&frame.color),
            robot: &robot,
        };
        let mut out = SegmentOutput {
            obstacles: &mut obstacles,
            workpieces: &mut workpieces,
        };
        let first = seg.step(&input, &mut out).unwrap();
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        let mut found = 0;
        for _ in 0..5 {
            found += seg.step(&input, &mut out).unwrap().obstacle_px;
        }
        let allocations = ALLOCATIONS.load(Ordering::Relaxed) - before;
        assert_eq!(allocations, 0, "{mode:?}");
        assert!(
            first.robot_px > 0 && (mode == Mode::Background || found > 0),
            "{mode:?}"
        );
    }
}
