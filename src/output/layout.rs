//! `semseq layout`: a Foxglove (and Lichtblick) layout for a run's sidecars (docs/foxglove.md).
//!
//! The file is Foxglove's exported layout JSON, the `LayoutData` type of Foxglove Studio's open
//! source (`@foxglove/studio-base`, now Lichtblick: `packages/suite-base/src/context/
//! CurrentLayoutContext/actions.ts`): `configById` (panel id -> panel config), `layout` (a
//! react-mosaic tree of panel ids: a leaf is an id, a split `{direction, first, second,
//! splitPercentage}`), `globalVariables`, `userNodes`, `playbackConfig` (`types/panels.ts`).
//! A panel id is `<panel type>!<suffix>` (`util/layout.ts`, `getPanelTypeFromId`). The panel
//! configs used:
//!
//! - `Image` (the 3D panel in image mode): `imageMode.imageTopic` (`panels/ThreeDeeRender/
//!   IRenderer.ts`, `ImageModeConfig`);
//! - `Plot`: `paths` of `{value, enabled, timestampMethod}` and the display fields of `PlotConfig`
//!   (`panels/Plot/config.ts`);
//! - `StateTransitions`: `paths` of `{value, timestampMethod}` and `isSynced`
//!   (`panels/StateTransitions/types.ts`).
//!
//! A message path is `<topic>.<field>`; every topic named here is one `semseq run` writes
//! ([`layout_topics`], tested against the files of a run), and `tools/foxglove-layout.schema.json`
//! is the JSON Schema the tests validate the layout against. Titles are set under both keys the
//! two apps read (`foxglovePanelTitle`, Lichtblick's `lichtblickPanelTitle`).

use serde_json::{json, Value};

use crate::format;
use crate::types::Method;

/// One plotted or charted message path: `<topic>.<field>` and its legend label.
fn path(topic: &str, field: &str, label: &str) -> Value {
    json!({"value": format!("{topic}.{field}"), "enabled": true, "label": label, "timestampMethod": "receiveTime"})
}

fn titled(mut config: Value, title: &str) -> Value {
    config["foxglovePanelTitle"] = json!(title);
    config["lichtblickPanelTitle"] = json!(title);
    config
}

fn plot(paths: Vec<Value>, title: &str) -> Value {
    titled(
        json!({
            "paths": paths,
            "showLegend": true,
            "legendDisplay": "floating",
            "showPlotValuesInLegend": true,
            "showXAxisLabels": true,
            "showYAxisLabels": true,
            "isSynced": true,
            "xAxisVal": "timestamp",
            "sidebarDimension": 240
        }),
        title,
    )
}

fn image(topic: &str, title: &str) -> Value {
    titled(json!({"imageMode": {"imageTopic": topic}}), title)
}

fn state_transitions(paths: Vec<Value>, title: &str) -> Value {
    titled(json!({"paths": paths, "isSynced": true}), title)
}

/// `first | second` (`row`) or `first` over `second` (`column`), `first` taking `percent`.
fn split(direction: &str, first: Value, second: Value, percent: f64) -> Value {
    json!({"direction": direction, "first": first, "second": second, "splitPercentage": percent})
}

/// Panels side by side (or stacked), each the same share.
fn even(direction: &str, mut panels: Vec<Value>) -> Value {
    if panels.len() == 1 {
        return panels.remove(0);
    }
    let first = panels.remove(0);
    let percent = 100.0 / (panels.len() + 1) as f64;
    split(direction, first, even(direction, panels), (percent * 100.0).round() / 100.0)
}

/// The layout for a run of `methods` (at least one): the query image beside each method's
/// matched image; below, the score and the matched reference index of each method over time,
/// the acceptance of each method and, with the semantic method, the segment labels of the
/// reference (`/semseq/segment`, in the reference sidecar, on the reference's timeline).
pub fn layout(methods: &[Method]) -> Value {
    let mut config = serde_json::Map::new();
    let mut images = vec![json!("Image!semseq_query")];
    config.insert("Image!semseq_query".into(), image(format::QUERY_IMAGE_TOPIC, "query"));
    for m in methods {
        let id = format!("Image!semseq_matched_{}", m.name());
        config.insert(id.clone(), image(&format::matched_image_topic(m.name()), &format!("{} match", m.name())));
        images.push(json!(id));
    }
    let per_method = |field: &str| -> Vec<Value> {
        methods.iter().map(|m| path(&format::match_topic(m.name()), field, m.name())).collect()
    };
    config.insert(
        "Plot!semseq_score".into(),
        plot(per_method("score"), "score (best / second best; lower = more distinctive)"),
    );
    config.insert("Plot!semseq_reference_index".into(), plot(per_method("reference_index"), "matched reference frame"));
    config.insert("StateTransitions!semseq_accepted".into(), state_transitions(per_method("accepted"), "accepted"));
    let mut states = vec![json!("StateTransitions!semseq_accepted")];
    if methods.contains(&Method::Semantic) {
        let seg =
            vec![path(format::SEGMENT_TOPIC, "label", "label"), path(format::SEGMENT_TOPIC, "segment_id", "segment")];
        config.insert("StateTransitions!semseq_segment".into(), state_transitions(seg, "reference segments"));
        states.push(json!("StateTransitions!semseq_segment"));
    }
    let plots = split("column", json!("Plot!semseq_score"), json!("Plot!semseq_reference_index"), 50.0);
    let lower = split("row", plots, even("column", states), 60.0);
    json!({
        "configById": config,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1.0},
        "layout": split("column", even("row", images), lower, 45.0)
    })
}

/// The layout as `semseq layout` writes it: pretty-printed, keys sorted, a final newline.
pub fn layout_json(methods: &[Method]) -> String {
    let mut s = serde_json::to_string_pretty(&layout(methods)).expect("a layout serialises");
    s.push('\n');
    s
}

/// The topics the message paths and image panels of a layout name (`<topic>.<field>` split at
/// the last `/` segment's first `.`), sorted, without repeats.
pub fn layout_topics(layout: &Value) -> Vec<String> {
    let mut topics = Vec::new();
    if let Some(config) = layout["configById"].as_object() {
        for panel in config.values() {
            if let Some(t) = panel["imageMode"]["imageTopic"].as_str() {
                topics.push(t.to_string());
            }
            for p in panel["paths"].as_array().into_iter().flatten() {
                if let Some(v) = p["value"].as_str() {
                    topics.push(topic_of_path(v).to_string());
                }
            }
        }
    }
    topics.sort();
    topics.dedup();
    topics
}

/// The topic of a message path `/a/b.field[0]`: up to the first `.` after the last `/`.
pub fn topic_of_path(path: &str) -> &str {
    let last = path.rfind('/').map_or(0, |i| i + 1);
    match path[last..].find('.') {
        Some(dot) => &path[..last + dot],
        None => path,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_layout_names_the_topics_of_its_methods() {
        let both = layout(&[Method::Vanilla, Method::Semantic]);
        assert_eq!(
            layout_topics(&both),
            [
                "/semseq/query_image",
                "/semseq/segment",
                "/semseq/semantic/match",
                "/semseq/semantic/matched_image",
                "/semseq/vanilla/match",
                "/semseq/vanilla/matched_image"
            ]
        );
        let vanilla = layout(&[Method::Vanilla]);
        assert_eq!(
            layout_topics(&vanilla),
            ["/semseq/query_image", "/semseq/vanilla/match", "/semseq/vanilla/matched_image"]
        );
        assert_eq!(topic_of_path("/semseq/vanilla/match.score"), "/semseq/vanilla/match");
        assert_eq!(topic_of_path("/a.b/c.d[0]"), "/a.b/c");
        assert_eq!(layout_json(&[Method::Semantic]), layout_json(&[Method::Semantic]));
    }

    #[test]
    fn every_panel_of_the_config_is_in_the_tree_once() {
        fn leaves(v: &Value, out: &mut Vec<String>) {
            match v {
                Value::String(s) => out.push(s.clone()),
                _ => {
                    leaves(&v["first"], out);
                    leaves(&v["second"], out);
                }
            }
        }
        for methods in [&[Method::Vanilla][..], &[Method::Semantic], &[Method::Vanilla, Method::Semantic]] {
            let l = layout(methods);
            let mut ids = Vec::new();
            leaves(&l["layout"], &mut ids);
            ids.sort();
            let mut config: Vec<String> = l["configById"].as_object().unwrap().keys().cloned().collect();
            config.sort();
            assert_eq!(ids, config);
        }
    }
}
