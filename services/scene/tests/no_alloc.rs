//! `Renderer::render` and `DepthNoise::apply` do not allocate after construction.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use dapf_depth_space::{Camera, Frame, Intrinsics};
use dapf_scene::{
    BoxShape, Capsule, DepthNoise, DepthNoiseConfig, RenderTarget, Renderer, SceneObject, Shape,
    Sphere,
};

/// Counts the allocations of the current thread (other test threads do not interfere).
struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|n| n.set(n.get() + 1));
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.with(|n| n.set(n.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

#[test]
fn render_and_noise_do_not_allocate() {
    let intrinsics = Intrinsics {
        fx: 615.0,
        fy: 615.0,
        cx: 319.5,
        cy: 239.5,
        width: 640,
        height: 480,
    };
    let camera = Camera::new(intrinsics, Frame::identity(), 0.001).unwrap();
    let mut renderer = Renderer::new(&camera);
    let mut noise = DepthNoise::new(DepthNoiseConfig {
        dropout: 0.05,
        ..DepthNoiseConfig::default()
    })
    .unwrap();
    let objects = [
        SceneObject::new(
            Shape::Box(BoxShape::axis_aligned([0.0, 0.3, 2.0], [2.0, 0.05, 2.0])),
            [90, 120, 160],
            1,
        ),
        SceneObject::new(
            Shape::Capsule(Capsule {
                a: [-0.3, 0.0, 1.8],
                b: [0.3, -0.2, 2.1],
                radius: 0.07,
            }),
            [200; 3],
            2,
        ),
        SceneObject::new(
            Shape::Sphere(Sphere {
                center: [0.4, -0.3, 1.5],
                radius: 0.11,
            }),
            [40, 40, 220],
            3,
        ),
        // Across the near plane: the fallback bounds path.
        SceneObject::new(
            Shape::Capsule(Capsule {
                a: [0.3, 0.0, -1.0],
                b: [0.3, 0.0, 1.0],
                radius: 0.05,
            }),
            [1; 3],
            4,
        ),
    ];
    let mut depth = vec![0u16; 640 * 480];
    let mut color = vec![0u8; 3 * 640 * 480];
    let mut labels = vec![0u8; 640 * 480];

    let before = allocations();
    for _ in 0..3 {
        renderer
            .render(
                &objects,
                RenderTarget {
                    depth: &mut depth,
                    color: Some(&mut color),
                    labels: Some(&mut labels),
                },
            )
            .unwrap();
        noise.apply(&mut depth, camera.depth_scale_m());
        renderer
            .render(&objects, RenderTarget::depth(&mut depth))
            .unwrap();
    }
    let after = allocations();
    assert_eq!(after - before, 0);
    // The counter does count: the frames drew something, and a Vec allocates.
    assert!(depth.iter().any(|&d| d != 0));
    let v = vec![1u8; 10];
    assert_eq!(allocations(), after + 1);
    drop(v);
}
