//! The viewer layout sent with the recording: three tabs, matches, segments (or reference, without
//! a segmentation) and, with ground truth, evaluation; the panels collapsed; the time panel on
//! [`QUERY_FRAME`], playing the whole query traversal in a loop.

use rerun::blueprint::components::{LoopMode, PanelState, PlayState};
use rerun::blueprint::{
    Blueprint, BlueprintPanel, ContainerLike, Horizontal, SelectionPanel, Spatial2DView, StateTimelineView, Tabs,
    TextDocumentView, TextLogView, TimePanel, TimeSeriesView, Vertical,
};
use rerun::{SeriesLines, SeriesPoints};

use super::attributes::{plotted_attributes, MAP};
use super::style::{method_color, series_color};
use super::{enhanced_path, method_path, RrdInput, PLAYBACK_FPS, QUERY_FRAME};
use crate::pipeline::MethodResult;

/// The blueprint of the recording of `input` (`map`: it has the attribute map).
pub(super) fn blueprint(input: &RrdInput, map: bool) -> Blueprint {
    let mut tabs: Vec<ContainerLike> = vec![matches_tab(input).into()];
    tabs.push(reference_tab(input, map));
    if !input.evaluations.is_empty() {
        tabs.push(evaluation_tab().into());
    }
    Blueprint::new(Tabs::new(tabs))
        .with_auto_views(false)
        // The views need the room; both panels stay one click away.
        .with_blueprint_panel(BlueprintPanel::new().with_state(PanelState::Collapsed))
        .with_selection_panel(SelectionPanel::new().with_state(PanelState::Collapsed))
        .with_time_panel(time_panel())
}

/// The time panel: on [`QUERY_FRAME`], playing from the first query at [`PLAYBACK_FPS`] and looping
/// over all of them, so that every view shows a query with a match a second after opening.
///
/// What Rerun 0.36.3 leaves: no blueprint setting for the time cursor; a live viewer (the web
/// viewer served by `rerun --serve-web`) otherwise follows the last query, which has no match; and
/// a blueprint time selection to loop over is dropped on the frame the timeline's first data
/// arrives (the viewer finds no selection yet, selects everything and turns looping off; its gRPC
/// proxy sends blueprints before any data), so the loop is over the whole traversal.
fn time_panel() -> TimePanel {
    TimePanel::new()
        .with_timeline(QUERY_FRAME)
        .with_fps(PLAYBACK_FPS)
        .with_play_state(PlayState::Playing)
        .with_loop_mode(LoopMode::All)
}

/// `/matches/<method>/<leaf>` of every method.
fn series(methods: &[MethodResult], leaf: &str) -> Vec<String> {
    methods.iter().map(|m| format!("/{}", method_path(m, leaf))).collect()
}

/// Tab 1, query timeline: images side by side (Fig. 7), the matrices (Fig. 5), the plots.
fn matches_tab(input: &RrdInput) -> Vertical {
    let methods = &input.run.methods;
    let mut images: Vec<ContainerLike> = vec![Spatial2DView::new("query").with_origin("query/image").into()];
    for m in methods {
        images.push(
            Spatial2DView::new(format!("{} match", m.method.name()))
                .with_origin(method_path(m, "reference_image"))
                .into(),
        );
    }
    if input.ground_truth.is_some() {
        images.push(Spatial2DView::new("true reference").with_origin("query/true_reference_image").into());
    }
    let mut matrices: Vec<ContainerLike> =
        vec![Spatial2DView::new(input.difference_source.unwrap_or("difference matrix D"))
            .with_origin("matrix/difference")
            .into()];
    for m in methods {
        matrices.push(
            Spatial2DView::new(format!("{} enhanced (window of the match)", m.method.name()))
                .with_origin(enhanced_path(m))
                .into(),
        );
    }
    Vertical::new([
        Horizontal::new(images).into(),
        Horizontal::new(matrices).into(),
        Horizontal::new(match_plots(input)).into(),
    ])
    .with_row_shares([3.0, 3.5, 2.5])
    .with_name("matches (timeline query_frame)")
}

/// The plots under the matrices: uniqueness ratio, match error (or matched index without
/// ground truth), and the decision / matched segment states.
fn match_plots(input: &RrdInput) -> Vec<ContainerLike> {
    let methods = &input.run.methods;
    let mut states = series(methods, "decision");
    if input.run.segmentation.is_some() {
        states.extend(series(methods, "segment"));
    }
    let mut plots: Vec<ContainerLike> =
        vec![styled(methods, TimeSeriesView::new("uniqueness ratio (accepted below the threshold)"), "score", false)
            .into()];
    if input.ground_truth.is_some() {
        plots.push(styled(methods, TimeSeriesView::new("match error (frames)"), "error", true).into());
    } else {
        plots.push(styled(methods, TimeSeriesView::new("matched reference index"), "reference_index", true).into());
    }
    plots.push(StateTimelineView::new("decision / matched segment").with_contents(states).into());
    plots
}

/// `view` showing every method's `leaf` series, named and coloured by the method.
///
/// Series names and colours as view overrides in the blueprint, not as static data: a static
/// SeriesLines without Scalars on the selected timeline is a visualizer error (a red mark on the
/// plots when `reference_frame` is selected; seen in the web viewer).
fn styled(methods: &[MethodResult], view: TimeSeriesView, leaf: &str, points: bool) -> TimeSeriesView {
    methods.iter().enumerate().fold(view.with_contents(series(methods, leaf)), |view, (i, m)| {
        let (name, color) = (m.method.name(), method_color(i));
        let path = method_path(m, leaf);
        if points {
            view.with_override(
                path,
                &SeriesPoints::new().with_names([name]).with_colors([color]).with_marker_sizes([2.0]),
            )
        } else {
            view.with_override(path, &SeriesLines::new().with_names([name]).with_colors([color]))
        }
    })
}

/// The plot of the attributes that vary most (None without attributes): along the reference on
/// `reference_frame`, the matched frame's along the query on `query_frame`.
fn attribute_plot(input: &RrdInput) -> Option<TimeSeriesView> {
    let plotted = plotted_attributes(input);
    let dims = input.attributes.map_or(0, |a| a.dims);
    (!plotted.is_empty()).then(|| {
        let which = if plotted.len() == dims {
            format!("all {dims}")
        } else {
            format!("the {} of {dims} that vary most", plotted.len())
        };
        plotted.iter().enumerate().fold(
            TimeSeriesView::new(format!("attributes of the reference frame shown ({which})"))
                .with_contents(["/reference/attributes/**"]),
            |view, (k, (_, name, path))| {
                view.with_override(
                    path.clone(),
                    &SeriesLines::new().with_names([name.as_str()]).with_colors([series_color(k)]),
                )
            },
        )
    })
}

/// The view of the attribute map along the reference with the frame shown as a line, where the
/// recording has the map (`map`).
fn attribute_map(map: bool) -> Option<Spatial2DView> {
    map.then(|| Spatial2DView::new("attributes along the reference (frame shown in red)").with_origin(MAP))
}

/// Title of the reference image on both timelines.
const REFERENCE_TITLE: &str = "reference frame";

/// Tab 2: the reference frame of the current query's match (on `query_frame`) or of the cursor
/// (on `reference_frame`), its segment and transitions (Fig. 1, Fig. 2), and its attributes.
fn reference_tab(input: &RrdInput, map: bool) -> ContainerLike {
    if input.run.segmentation.is_some() {
        return segments_tab(input, map).into();
    }
    let image = Spatial2DView::new(REFERENCE_TITLE).with_origin("reference/image");
    let first: ContainerLike = if input.attributes.is_some() {
        // The frame's document (its top attributes) beside its image.
        let document = TextDocumentView::new("the frame").with_origin("reference/segment/top_attributes");
        Horizontal::new([image.into(), document.into()]).with_column_shares([1.0, 1.0]).into()
    } else {
        image.into()
    };
    let mut rows: Vec<ContainerLike> = vec![first];
    let mut shares = vec![3.0];
    if let Some(map) = attribute_map(map) {
        rows.push(map.into());
        shares.push(1.5);
    }
    if let Some(plot) = attribute_plot(input) {
        rows.push(plot.into());
        shares.push(2.0);
    }
    match rows.len() {
        1 => rows.remove(0),
        _ => Vertical::new(rows).with_row_shares(shares).with_name("reference").into(),
    }
}

/// Tab 2 with a segmentation: the reference frame shown (and the true reference), the frames
/// around the nearest transition and the frame's document; the attribute map, the segment states
/// and the attribute plot, next to the transitions; the segment table.
fn segments_tab(input: &RrdInput, map: bool) -> Vertical {
    let mut top: Vec<ContainerLike> = vec![Spatial2DView::new(REFERENCE_TITLE).with_origin("reference/image").into()];
    let mut columns = vec![1.0];
    if input.ground_truth.is_some() {
        top.push(Spatial2DView::new("true reference").with_origin("query/true_reference_image").into());
        columns.push(1.0);
    }
    top.push(Spatial2DView::new("before the nearest transition").with_origin("reference/transition/before").into());
    top.push(Spatial2DView::new("after the nearest transition").with_origin("reference/transition/after").into());
    top.push(TextDocumentView::new("the frame and its segment").with_origin("reference/segment/top_attributes").into());
    // The images keep their size (they are wider than tall); the document needs the width.
    columns.extend([1.0, 1.0, 1.6]);
    let mut timelines: Vec<ContainerLike> = Vec::new();
    let mut shares = Vec::new();
    if let Some(map) = attribute_map(map) {
        timelines.push(map.into());
        shares.push(2.0);
    }
    if let Some(plot) = attribute_plot(input) {
        timelines.push(plot.into());
        shares.push(2.2);
    }
    let mut states = vec!["/reference/segment".to_string()];
    if input.ground_truth.is_some() {
        states.push("/query/true_segment".into());
    }
    let title = if input.ground_truth.is_some() {
        "segment of the frame (and of the true reference)"
    } else {
        "segment of the frame"
    };
    timelines.insert(timelines.len().min(1), StateTimelineView::new(title).with_contents(states).into());
    shares.insert(shares.len().min(1), 1.8);
    let middle = Horizontal::new([
        Vertical::new(timelines).with_row_shares(shares).into(),
        TextLogView::new("transitions").with_origin("reference/transitions").into(),
    ])
    .with_column_shares([2.2, 1.0]);
    Vertical::new([
        Horizontal::new(top).with_column_shares(columns).into(),
        middle.into(),
        TextDocumentView::new("all segments").with_origin("reference/segments").into(),
    ])
    .with_row_shares([2.4, 4.6, 1.6])
    .with_name("segments")
}

/// Tab 3: precision-recall, the figure `semseq eval` draws, beside the table.
fn evaluation_tab() -> Horizontal {
    Horizontal::new([
        Spatial2DView::new("precision-recall").with_origin("eval/pr").into(),
        TextDocumentView::new("evaluation").with_origin("eval/summary").into(),
    ])
    .with_column_shares([3.0, 2.0])
    .with_name("evaluation")
}
