//! Logging to the recording stream: entities at the current time or static, images downsampled
//! to the side limit, scalar series as columns; every failure becomes an [`RrdError`].

use rerun::components::Radius;
use rerun::{
    Clear, ColorModel, EntityPath, Image, Points2D, RecordingStream, RecordingStreamError, Rgba32, Scalars, TimeColumn,
};

use super::render::downsample;
use super::{RrdError, MESSAGE_LOG_TIME};
use crate::types::GreyImage;

/// The stream being written and the largest side of an image in it.
pub(super) struct Writer<'r> {
    /// The open recording (see `super::open`).
    pub(super) rec: &'r RecordingStream,
    /// [`super::RrdInput::max_side`], at least 1.
    pub(super) max_side: usize,
}

impl<'r> Writer<'r> {
    /// A writer on `rec` for images of at most `max_side` pixels a side (0 counts as 1).
    pub(super) fn new(rec: &'r RecordingStream, max_side: usize) -> Self {
        Writer { rec, max_side: max_side.max(1) }
    }
}

impl Writer<'_> {
    /// Log `data` to `entity` at the stream's current time.
    pub(super) fn log(&self, entity: &str, data: &impl rerun::AsComponents) -> Result<(), RrdError> {
        self.rec.log(entity, data).map_err(|e| log_err(entity, e))
    }

    /// Log `data` to `entity` as static (timeless).
    pub(super) fn log_static(&self, entity: &str, data: &impl rerun::AsComponents) -> Result<(), RrdError> {
        self.rec.log_static(entity, data).map_err(|e| log_err(entity, e))
    }

    /// Log a camera frame to `entity`, block-averaged down to [`Self::max_side`].
    pub(super) fn image(&self, entity: &str, img: &GreyImage) -> Result<(), RrdError> {
        let img = downsample(img, self.max_side);
        self.log(entity, &grey(&img.pixels, img.width, img.height))
    }

    /// `entity` shows `img`; without one it is cleared and `<entity>/no_match` shows `label` in
    /// the middle of a `size` image, so that the previous match is not left on screen.
    /// `labelled` says whether the label is shown (None before the first frame) and is updated:
    /// the label is logged, and cleared, only where that changes.
    pub(super) fn image_or_label(
        &self,
        entity: &str,
        img: Option<&GreyImage>,
        label: &str,
        size: (usize, usize),
        labelled: &mut Option<bool>,
    ) -> Result<(), RrdError> {
        let child = format!("{entity}/no_match");
        match img {
            Some(img) => {
                self.image(entity, img)?;
                if *labelled == Some(true) {
                    self.log(&child, &Clear::flat())?;
                }
                *labelled = Some(false);
            }
            None if *labelled != Some(true) => {
                self.log(entity, &Clear::flat())?;
                self.log(
                    &child,
                    &Points2D::new([[size.0 as f32 / 2.0, size.1 as f32 / 2.0]])
                        .with_labels([label])
                        .with_colors([Rgba32::from_rgb(150, 150, 150)])
                        .with_radii([Radius::new_ui_points(2.0)]),
                )?;
                *labelled = Some(true);
            }
            None => {}
        }
        Ok(())
    }

    /// `rows` = (frame index on `timeline`, value); the indices were validated against `times`
    /// (the log times of that traversal), which go on [`MESSAGE_LOG_TIME`] (None: only
    /// `timeline`).
    pub(super) fn scalar_columns(
        &self,
        entity: impl Into<EntityPath>,
        timeline: &'static str,
        times: Option<&[u64]>,
        rows: &[(usize, f64)],
    ) -> Result<(), RrdError> {
        let entity = entity.into();
        if rows.is_empty() {
            return Ok(());
        }
        let mut indexes = vec![TimeColumn::new_sequence(timeline, rows.iter().map(|&(i, _)| seq(i)))];
        if let Some(times) = times {
            indexes.push(TimeColumn::new_timestamp_nanos_since_epoch(
                MESSAGE_LOG_TIME,
                rows.iter().map(|&(i, _)| nanos(times[i])),
            ));
        }
        let columns = Scalars::new(rows.iter().map(|&(_, v)| v))
            .columns_of_unit_batches()
            .map_err(|e| RrdError::Serialize { entity: entity.to_string(), source: Box::new(e) })?;
        self.rec.send_columns(entity.clone(), indexes, columns).map_err(|e| log_err(&entity.to_string(), e))
    }
}

/// The size of the reference images in the recording (the first one's, downsampled): where a
/// "no match" label goes.
pub(super) fn image_size(images: &[GreyImage], max_side: usize) -> (usize, usize) {
    images.first().map_or((64, 32), |img| {
        let small = downsample(img, max_side);
        (small.width, small.height)
    })
}

/// A grey (luminance) Rerun image of `width` x `height` pixels.
pub(super) fn grey(pixels: &[u8], width: usize, height: usize) -> Image {
    Image::from_elements(pixels, [dim_u32(width), dim_u32(height)], ColorModel::L)
}

fn dim_u32(n: usize) -> u32 {
    u32::try_from(n).unwrap_or(u32::MAX)
}

/// MCAP log time (u64 ns) as a Rerun timestamp (i64 ns), saturating after the year 2262.
pub(super) fn nanos(t: u64) -> i64 {
    i64::try_from(t).unwrap_or(i64::MAX)
}

/// A frame index as a Rerun sequence time.
pub(super) fn seq(i: usize) -> i64 {
    i64::try_from(i).unwrap_or(i64::MAX)
}

fn log_err(entity: &str, e: RecordingStreamError) -> RrdError {
    RrdError::Log { entity: entity.to_owned(), source: Box::new(e) }
}
