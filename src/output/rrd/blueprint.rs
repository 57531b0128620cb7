//! The viewer layout sent with the recording: three tabs, matches (query timeline), segments or
//! reference (reference timeline) and, with ground truth, evaluation; the panels collapsed and
//! the time panel on [`QUERY_FRAME`].

use rerun::blueprint::components::PanelState;
use rerun::blueprint::{
    Blueprint, BlueprintPanel, ContainerLike, Horizontal, SelectionPanel, Spatial2DView, StateTimelineView, Tabs,
    TextDocumentView, TextLogView, TimePanel, TimeSeriesView, Vertical,
};
use rerun::{SeriesLines, SeriesPoints};

use super::attributes::plotted_attributes;
use super::style::{method_color, series_color};
use super::{enhanced_path, method_path, RrdInput, QUERY_FRAME};
use crate::pipeline::MethodResult;

/// The blueprint of the recording of `input`.
pub(super) fn blueprint(input: &RrdInput) -> Blueprint {
    let mut tabs: Vec<ContainerLike> = vec![matches_tab(input).into()];
    tabs.push(reference_tab(input));
    if !input.evaluations.is_empty() {
        tabs.push(evaluation_tab().into());
    }
    Blueprint::new(Tabs::new(tabs))
        .with_auto_views(false)
        // The views need the room; both panels stay one click away.
        .with_blueprint_panel(BlueprintPanel::new().with_state(PanelState::Collapsed))
        .with_selection_panel(SelectionPanel::new().with_state(PanelState::Collapsed))
        .with_time_panel(TimePanel::new().with_timeline(QUERY_FRAME))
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

/// The plot of the attributes that vary most along the reference (None without attributes).
fn attribute_plot(input: &RrdInput) -> Option<TimeSeriesView> {
    let plotted = plotted_attributes(input);
    let dims = input.attributes.map_or(0, |a| a.dims);
    (!plotted.is_empty()).then(|| {
        let title = if plotted.len() == dims {
            format!("attributes along the reference (all {dims})")
        } else {
            format!("attributes along the reference (the {} of {dims} that vary most)", plotted.len())
        };
        plotted.iter().enumerate().fold(
            TimeSeriesView::new(title).with_contents(["/reference/attributes/**"]),
            |view, (k, (_, name, path))| {
                view.with_override(
                    path.clone(),
                    &SeriesLines::new().with_names([name.as_str()]).with_colors([series_color(k)]),
                )
            },
        )
    })
}

/// Tab 2, reference timeline: the traversal, its segments and transitions (Fig. 1, Fig. 2), and
/// the attributes that vary most along it.
fn reference_tab(input: &RrdInput) -> ContainerLike {
    let plot = attribute_plot(input);
    if input.run.segmentation.is_some() {
        return segments_tab(plot).into();
    }
    let image = Spatial2DView::new("reference (timeline reference_frame)").with_origin("reference/image");
    match plot {
        Some(plot) => Vertical::new([image.into(), plot.into()])
            .with_row_shares([3.0, 2.0])
            .with_name("reference (timeline reference_frame)")
            .into(),
        None => image.into(),
    }
}

/// Tab 2 with a segmentation: the images around the last transition and the current segment,
/// the attribute plot above the segment states next to the transitions, the segment table.
fn segments_tab(attribute_plot: Option<TimeSeriesView>) -> Vertical {
    let top = Horizontal::new([
        Spatial2DView::new("reference").with_origin("reference/image").into(),
        Spatial2DView::new("before the last transition").with_origin("reference/transition/before").into(),
        Spatial2DView::new("after the last transition").with_origin("reference/transition/after").into(),
        TextDocumentView::new("current segment").with_origin("reference/segment/top_attributes").into(),
    ])
    // The images keep their size (they are wider than tall); the document needs the width.
    .with_column_shares([1.0, 1.0, 1.0, 1.5]);
    let mut timelines: Vec<ContainerLike> = Vec::new();
    let mut shares = Vec::new();
    if let Some(plot) = attribute_plot {
        timelines.push(plot.into());
        shares.push(3.0);
    }
    timelines.push(StateTimelineView::new("segments").with_contents(["/reference/segment"]).into());
    shares.push(1.2);
    let middle = Horizontal::new([
        Vertical::new(timelines).with_row_shares(shares).into(),
        TextLogView::new("transitions").with_origin("reference/transitions").into(),
    ])
    .with_column_shares([2.0, 1.0]);
    Vertical::new([
        top.into(),
        middle.into(),
        TextDocumentView::new("all segments").with_origin("reference/segments").into(),
    ])
    .with_row_shares([2.7, 3.3, 2.3])
    .with_name("segments (timeline reference_frame)")
}

/// Tab 3: precision-recall.
fn evaluation_tab() -> Horizontal {
    Horizontal::new([
        Spatial2DView::new("PR curves (x = recall, y = 1 - precision)").with_origin("eval/pr").into(),
        TextDocumentView::new("evaluation").with_origin("eval/summary").into(),
    ])
    .with_column_shares([3.0, 2.0])
    .with_name("evaluation")
}
