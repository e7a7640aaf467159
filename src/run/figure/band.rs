//! Drawing a picture one horizontal band at a time: a backend the size of the whole picture that
//! keeps only the pixels of rows `top..top + height` (the rest are clipped), so a figure is drawn
//! once per band into a small buffer instead of once into a buffer of the whole picture.
//! (The logger draws Figure 1 at the end of a run; a whole 1800 × 1560 RGB buffer was 8 MiB of
//! its peak memory.)

use plotters::prelude::*;
use plotters_backend::{BackendColor, BackendCoord, BackendStyle, DrawingErrorKind};

/// The rows `top..top + band height` of a `size` picture, drawn into `inner`.
pub struct Band<'a> {
    pub inner: BitMapBackend<'a>,
    pub top: i32,
    pub size: (u32, u32),
}

impl Band<'_> {
    fn shift(&self, (x, y): BackendCoord) -> BackendCoord {
        (x, y - self.top)
    }
}

/// `points` moved up by `top`: into the rows of a band that starts there.
fn shifted(
    top: i32,
    points: impl IntoIterator<Item = BackendCoord>,
) -> impl Iterator<Item = BackendCoord> {
    points.into_iter().map(move |(x, y)| (x, y - top))
}

type Failure<'a> = DrawingErrorKind<<BitMapBackend<'a> as DrawingBackend>::ErrorType>;

impl<'a> DrawingBackend for Band<'a> {
    type ErrorType = <BitMapBackend<'a> as DrawingBackend>::ErrorType;

    fn get_size(&self) -> (u32, u32) {
        self.size
    }

    fn ensure_prepared(&mut self) -> Result<(), Failure<'a>> {
        self.inner.ensure_prepared()
    }

    fn present(&mut self) -> Result<(), Failure<'a>> {
        self.inner.present()
    }

    fn draw_pixel(&mut self, point: BackendCoord, color: BackendColor) -> Result<(), Failure<'a>> {
        let point = self.shift(point);
        self.inner.draw_pixel(point, color)
    }

    fn draw_line<S: BackendStyle>(
        &mut self,
        from: BackendCoord,
        to: BackendCoord,
        style: &S,
    ) -> Result<(), Failure<'a>> {
        let (from, to) = (self.shift(from), self.shift(to));
        self.inner.draw_line(from, to, style)
    }

    fn draw_rect<S: BackendStyle>(
        &mut self,
        upper_left: BackendCoord,
        bottom_right: BackendCoord,
        style: &S,
        fill: bool,
    ) -> Result<(), Failure<'a>> {
        let (a, b) = (self.shift(upper_left), self.shift(bottom_right));
        self.inner.draw_rect(a, b, style, fill)
    }

    fn draw_path<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        path: I,
        style: &S,
    ) -> Result<(), Failure<'a>> {
        self.inner.draw_path(shifted(self.top, path), style)
    }

    fn draw_circle<S: BackendStyle>(
        &mut self,
        center: BackendCoord,
        radius: u32,
        style: &S,
        fill: bool,
    ) -> Result<(), Failure<'a>> {
        let center = self.shift(center);
        self.inner.draw_circle(center, radius, style, fill)
    }

    fn fill_polygon<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        vert: I,
        style: &S,
    ) -> Result<(), Failure<'a>> {
        self.inner.fill_polygon(shifted(self.top, vert), style)
    }
}
