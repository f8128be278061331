//! The JSON/TOML form of shapes and objects, and validation messages.

use dapf_scene::{BoxShape, Capsule, SceneObject, Shape, ShapeError, Sphere};

#[test]
fn json_forms_round_trip() {
    let cases = [
        r#"{"sphere":{"center":[1.0,0.0,0.5],"radius":0.1}}"#,
        r#"{"box":{"center":[0.5,0.0,-0.025],"size":[1.5,1.0,0.05]}}"#,
        r#"{"box":{"center":[0,0,1],"size":[1,2,3],"rotation":[[0,-1,0],[1,0,0],[0,0,1]]}}"#,
        r#"{"capsule":{"a":[0,0,0],"b":[0,0,0.18],"radius":0.08}}"#,
    ];
    let parsed: Vec<Shape> = cases
        .iter()
        .map(|s| serde_json::from_str(s).unwrap())
        .collect();
    assert_eq!(
        parsed[0],
        Shape::Sphere(Sphere {
            center: [1.0, 0.0, 0.5],
            radius: 0.1
        })
    );
    assert_eq!(
        parsed[1],
        Shape::Box(BoxShape::axis_aligned([0.5, 0.0, -0.025], [1.5, 1.0, 0.05]))
    );
    let Shape::Box(rotated) = parsed[2] else {
        panic!("not a box")
    };
    assert_eq!(
        rotated.rotation,
        [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    );
    assert_eq!(
        parsed[3],
        Shape::Capsule(Capsule {
            a: [0.0; 3],
            b: [0.0, 0.0, 0.18],
            radius: 0.08
        })
    );
    for shape in &parsed {
        shape.validate().unwrap();
        let json = serde_json::to_string(shape).unwrap();
        assert_eq!(
            &serde_json::from_str::<Shape>(&json).unwrap(),
            shape,
            "{json}"
        );
    }
}

#[test]
fn objects_from_toml_with_defaults() {
    #[derive(serde::Deserialize)]
    struct Scene {
        objects: Vec<SceneObject>,
    }
    let scene: Scene = toml::from_str(
        r#"
        [[objects]]
        shape = { sphere = { center = [0.9, -0.8, 0.75], radius = 0.11 } }
        color_bgr = [40, 40, 220]
        label = 4

        [[objects]]
        shape = { capsule = { a = [0.9, -0.8, -0.1], b = [0.9, -0.8, 0.45], radius = 0.18 } }
        "#,
    )
    .unwrap();
    assert_eq!(scene.objects[0].label, 4);
    assert_eq!(scene.objects[0].color_bgr, [40, 40, 220]);
    assert_eq!(scene.objects[1].label, 1);
    assert_eq!(scene.objects[1].color_bgr, [128, 128, 128]);
    let json = serde_json::to_string(&scene.objects[0]).unwrap();
    assert_eq!(
        serde_json::from_str::<SceneObject>(&json).unwrap(),
        scene.objects[0]
    );
}

#[test]
fn unknown_kinds_and_fields_are_rejected() {
    for bad in [
        r#"{"cone":{"center":[0,0,0],"radius":1}}"#,
        r#"{"sphere":{"center":[0,0,0],"radius":1,"colour":3}}"#,
        r#"{"sphere":{"center":[0,0],"radius":1}}"#,
        r#"{"capsule":{"a":[0,0,0],"radius":1}}"#,
    ] {
        assert!(serde_json::from_str::<Shape>(bad).is_err(), "{bad}");
    }
}

#[test]
fn validation_errors_name_the_field() {
    let cases: [(Shape, &str); 7] = [
        (
            Shape::Sphere(Sphere {
                center: [0.0, 0.0, 1.0],
                radius: -0.1,
            }),
            "sphere.radius = -0.1 must be > 0",
        ),
        (
            Shape::Sphere(Sphere {
                center: [0.0, f64::NAN, 1.0],
                radius: 0.1,
            }),
            "sphere.center[1] = NaN is not finite",
        ),
        (
            Shape::Box(BoxShape::axis_aligned([0.0; 3], [1.0, 0.0, 1.0])),
            "box.size[1] = 0 must be > 0",
        ),
        (
            Shape::Box(BoxShape::axis_aligned([0.0, 0.0, f64::INFINITY], [1.0; 3])),
            "box.center[2] = inf is not finite",
        ),
        (
            Shape::Box(BoxShape {
                center: [0.0; 3],
                size: [1.0; 3],
                rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, f64::NAN], [0.0, 0.0, 1.0]],
            }),
            "box.rotation[1][2] = NaN is not finite",
        ),
        (
            Shape::Capsule(Capsule {
                a: [0.0, 0.0, f64::NAN],
                b: [0.0; 3],
                radius: 0.1,
            }),
            "capsule.a[2] = NaN is not finite",
        ),
        (
            Shape::Capsule(Capsule {
                a: [0.0; 3],
                b: [0.0; 3],
                radius: 0.0,
            }),
            "capsule.radius = 0 must be > 0",
        ),
    ];
    for (shape, message) in cases {
        let err = shape.validate().unwrap_err();
        assert_eq!(err.to_string(), message);
        assert!(SceneObject::new(shape, [0; 3], 1).validate().is_err());
    }
    // A reflection and a scaled matrix are not rotations.
    for rotation in [
        [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        [[1.1, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
    ] {
        let shape = Shape::Box(BoxShape {
            center: [0.0; 3],
            size: [1.0; 3],
            rotation,
        });
        let err = shape.validate().unwrap_err();
        assert!(matches!(err, ShapeError::Rotation { .. }), "{err}");
        assert!(err
            .to_string()
            .starts_with("box.rotation is not a rotation"));
    }
}
