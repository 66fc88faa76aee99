//! Every built-in `X_rendered.ron` is `X.ron` with rendered vision and nothing else:
//! each block of X has the same kind, rate and parameters in X_rendered (so a rendered
//! graph cannot drift from the modelled one it is compared with); `camera_render` draws
//! exactly the world of the modelled camera and uses the detector's camera model; the
//! only wire of X that X_rendered changes is the one carrying the detections.

use dart_blocks::camera_model::CameraModel;
use dart_framework::Graph;
use dart_framework::graph::{FsSource, MemSource, load_checked};
use dart_sim::world::World;

fn load(name: &str) -> Graph {
    let reg = dart::registry().unwrap();
    let builtin = MemSource {
        files: dart_graphs::FILES
            .iter()
            .map(|(n, t)| (n.to_string(), t.to_string()))
            .collect(),
    };
    let src = FsSource {
        builtin: Some(&builtin),
    };
    load_checked(&src, name, &reg, &[]).unwrap_or_else(|e| panic!("{name}: {e:?}"))
}

/// (block name, kind, rate, every parameter as RON text without blanks).
fn blocks(g: &Graph) -> Vec<(String, String, u32, Vec<String>)> {
    g.blocks
        .iter()
        .map(|b| {
            let params = b
                .spec
                .params
                .iter()
                .map(|p| {
                    let t = b.params.text(p.name).unwrap_or("");
                    format!("{}={}", p.name, t.split_whitespace().collect::<String>())
                })
                .collect();
            (b.name.clone(), b.kind.clone(), b.rate_hz, params)
        })
        .collect()
}

/// `from.port -> to.port` of every wire.
fn wires(g: &Graph) -> Vec<String> {
    g.wires
        .iter()
        .map(|w| {
            let (f, t) = (&g.blocks[w.from], &g.blocks[w.to]);
            format!(
                "{}.{} -> {}.{}",
                f.name, f.spec.outputs[w.from_port].name, t.name, t.spec.inputs[w.to_port].name
            )
        })
        .collect()
}

fn param<T: serde::de::DeserializeOwned>(g: &Graph, block: &str, name: &str) -> T {
    let b = &g.blocks[g.block(block).unwrap_or_else(|| panic!("no block {block}"))];
    b.params
        .parse(name)
        .unwrap_or_else(|e| panic!("{block}.{name}: {e:?}"))
}

#[test]
fn rendered_graphs_are_their_modelled_twins_plus_rendering() {
    let rendered: Vec<&str> = dart_graphs::FILES
        .iter()
        .map(|(n, _)| *n)
        .filter(|n| n.ends_with("_rendered.ron"))
        .collect();
    assert_eq!(rendered.len(), 6, "{rendered:?}");
    for name in rendered {
        let twin = name.replace("_rendered.ron", ".ron");
        let (r, m) = (load(name), load(&twin));
        // the modelled camera (`camera`, or `camera_model` in hil_dart2.ron, where
        // `camera` is the drone's device)
        let cam = m
            .blocks
            .iter()
            .find(|b| b.kind == "marker_camera")
            .map(|b| b.name.clone())
            .unwrap_or_else(|| panic!("{twin}: no marker_camera"));
        let markers = format!("{cam}.markers -> ");
        // the modelled graph's blocks, unchanged
        let rb = blocks(&r);
        for b in blocks(&m) {
            assert!(rb.contains(&b), "{name}: block {} differs from {twin}", b.0);
        }
        let extra: Vec<&str> = rb
            .iter()
            .filter(|b| m.block(&b.0).is_none())
            .map(|b| b.1.as_str())
            .collect();
        assert_eq!(extra, ["camera_render", "marker_detector"], "{name}");
        // the same wires but the detections', which now come from the detector
        let rw = wires(&r);
        let changed: Vec<String> = wires(&m).into_iter().filter(|w| !rw.contains(w)).collect();
        assert_eq!(changed.len(), 1, "{name}: {changed:?}");
        assert!(changed[0].starts_with(&markers), "{name}: {changed:?}");
        let consumer = changed[0].trim_start_matches(&markers);
        assert!(
            rw.contains(&format!("detector.detections -> {consumer}")),
            "{name}"
        );
        // the world the camera would report is the world that is drawn
        let w_model: World = param(&m, &cam, "world");
        let w_drawn: World = param(&r, "render", "world");
        assert_eq!(w_model, w_drawn, "{name}");
        let tags: Vec<dart_sim::camera_render::WorldTag> = param(&r, "render", "tags");
        assert!(tags.is_empty(), "{name}: extra tags {tags:?}");
        // one camera model for drawing and measuring
        let c_render: CameraModel = param(&r, "render", "camera");
        let c_detect: CameraModel = param(&r, "detector", "camera");
        assert_eq!(c_render, c_detect, "{name}");
    }
}
