//! Frames as pictures: a contact sheet, PNG bytes and an animated GIF.
//!
//! The GIF has one palette for the whole clip (at most 256 colours, by median cut of the colours of
//! up to 16 of its frames), so colours do not flicker from frame to frame, and
//! each frame after the first stores only the rectangle that changed. The same frames give the
//! same bytes.

use crate::SimError;
use mujoco_rs::renderer::png;

/// An RGB picture, 8 bits per channel, rows from the top.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    width: u32,
    height: u32,
    rgb: Vec<u8>,
}

impl Frame {
    /// A frame of `width` x `height` pixels from `rgb` (3 bytes a pixel, row by row from the
    /// top); a size of zero or a buffer of another length is an error.
    pub fn new(width: u32, height: u32, rgb: Vec<u8>) -> Result<Self, SimError> {
        let expected = 3 * width as usize * height as usize;
        if width == 0 || height == 0 || rgb.len() != expected {
            return Err(SimError::Render {
                reason: format!("a {width} x {height} frame needs {expected} RGB bytes, got {}", rgb.len()),
            });
        }
        Ok(Frame { width, height, rgb })
    }

    /// A frame of one colour.
    pub fn filled(width: u32, height: u32, colour: [u8; 3]) -> Result<Self, SimError> {
        Frame::new(width, height, colour.repeat(width as usize * height as usize))
    }

    /// Width (px).
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height (px).
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The RGB bytes, row by row from the top.
    pub fn rgb(&self) -> &[u8] {
        &self.rgb
    }

    /// The colour at column `x`, row `y` (from the top-left), or `None` outside the frame.
    pub fn pixel(&self, x: u32, y: u32) -> Option<[u8; 3]> {
        (x < self.width && y < self.height).then(|| {
            let i = 3 * (y as usize * self.width as usize + x as usize);
            [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
        })
    }

    /// The frame as a PNG file's bytes.
    pub fn to_png(&self) -> Result<Vec<u8>, SimError> {
        let failed = |e: png::EncodingError| SimError::Render { reason: format!("encoding a PNG: {e}") };
        let mut out = Vec::new();
        let mut encoder = png::Encoder::new(&mut out, self.width, self.height);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        encoder.set_compression(png::Compression::Balanced);
        let mut writer = encoder.write_header().map_err(failed)?;
        writer.write_image_data(&self.rgb).map_err(failed)?;
        writer.finish().map_err(failed)?;
        Ok(out)
    }

    /// Copies `tile` into this frame with its top-left corner at (`x`, `y`), clipped to the frame.
    fn paste(&mut self, tile: &Frame, x: u32, y: u32) {
        let w = tile.width.min(self.width.saturating_sub(x)) as usize;
        for row in 0..tile.height.min(self.height.saturating_sub(y)) as usize {
            let from = 3 * row * tile.width as usize;
            let to = 3 * ((y as usize + row) * self.width as usize + x as usize);
            self.rgb[to..to + 3 * w].copy_from_slice(&tile.rgb[from..from + 3 * w]);
        }
    }
}

/// The indices of `count` frames spread evenly over `total` (first and last included), for a
/// contact sheet; all of them when `total <= count`.
pub fn evenly_spaced(total: usize, count: usize) -> Vec<usize> {
    if total <= count {
        return (0..total).collect();
    }
    match count {
        0 => Vec::new(),
        1 => vec![0],
        _ => (0..count).map(|i| (i * (total - 1) + (count - 1) / 2) / (count - 1)).collect(),
    }
}

/// The frames side by side, `columns` to a row in reading order, `gap_px` of `background`
/// between them and around. Every frame must have the first one's size.
pub fn contact_sheet(frames: &[Frame], columns: u32, gap_px: u32, background: [u8; 3]) -> Result<Frame, SimError> {
    let bad = |reason: String| Err(SimError::Render { reason });
    let Some(first) = frames.first() else { return bad("a contact sheet needs at least one frame".into()) };
    if columns == 0 {
        return bad("a contact sheet needs at least one column".into());
    }
    if let Some((i, f)) = frames.iter().enumerate().find(|(_, f)| (f.width, f.height) != (first.width, first.height)) {
        return bad(format!("frame {i} is {} x {}, frame 0 is {} x {}", f.width, f.height, first.width, first.height));
    }
    let columns = columns.min(frames.len() as u32);
    let rows = (frames.len() as u32).div_ceil(columns);
    let (cell_w, cell_h) = (first.width + gap_px, first.height + gap_px);
    let mut sheet = Frame::filled(columns * cell_w + gap_px, rows * cell_h + gap_px, background)?;
    for (i, frame) in frames.iter().enumerate() {
        let (c, r) = (i as u32 % columns, i as u32 / columns);
        sheet.paste(frame, gap_px + c * cell_w, gap_px + r * cell_h);
    }
    Ok(sheet)
}

/// The frames as an animated GIF that loops, each shown for `delay_cs` hundredths of a second.
/// Every frame must have the first one's size, at most 65,535 px a side.
pub fn gif(frames: &[Frame], delay_cs: u16) -> Result<Vec<u8>, SimError> {
    let bad = |reason: String| SimError::Render { reason };
    let failed = |e: gif::EncodingError| bad(format!("encoding a GIF: {e}"));
    let first = frames.first().ok_or_else(|| bad("a GIF needs at least one frame".into()))?;
    if let Some((i, _)) = frames.iter().enumerate().find(|(_, f)| (f.width, f.height) != (first.width, first.height)) {
        return Err(bad(format!("frame {i} is not of frame 0's size {} x {}", first.width, first.height)));
    }
    let side = |v: u32| u16::try_from(v).map_err(|_| bad(format!("a GIF side is at most 65535 px, not {v}")));
    let (w, h) = (side(first.width)?, side(first.height)?);
    let mut palette = Palette::of(frames);
    let mut out = Vec::new();
    let mut encoder = gif::Encoder::new(&mut out, w, h, &palette.rgb).map_err(failed)?;
    encoder.set_repeat(gif::Repeat::Infinite).map_err(failed)?;
    let mut previous: Option<Vec<u8>> = None;
    for frame in frames {
        let indices = palette.indices(frame);
        // After the first frame, only the rectangle that changed; the rest stays on screen.
        let (x0, y0, x1, y1) = match &previous {
            None => (0, 0, first.width, first.height),
            Some(before) => changed_rectangle(before, &indices, first.width, first.height),
        };
        let mut sub = Vec::with_capacity(((x1 - x0) * (y1 - y0)) as usize);
        for y in y0..y1 {
            let row = (y * first.width) as usize;
            sub.extend_from_slice(&indices[row + x0 as usize..row + x1 as usize]);
        }
        let mut gif_frame = gif::Frame::from_indexed_pixels(side(x1 - x0)?, side(y1 - y0)?, sub, None);
        gif_frame.left = side(x0)?;
        gif_frame.top = side(y0)?;
        gif_frame.delay = delay_cs;
        gif_frame.dispose = gif::DisposalMethod::Keep;
        encoder.write_frame(&gif_frame).map_err(failed)?;
        previous = Some(indices);
    }
    encoder.into_inner().map_err(failed)?;
    Ok(out)
}

/// The smallest rectangle `[x0, x1) x [y0, y1)` holding every pixel that differs; one pixel when
/// none does (a GIF frame is never empty).
fn changed_rectangle(before: &[u8], after: &[u8], width: u32, height: u32) -> (u32, u32, u32, u32) {
    let (mut x0, mut y0, mut x1, mut y1) = (width, height, 0, 0);
    for y in 0..height {
        let row = (y * width) as usize;
        let (b, a) = (&before[row..row + width as usize], &after[row..row + width as usize]);
        let Some(first) = b.iter().zip(a).position(|(p, q)| p != q) else { continue };
        let last = b.iter().zip(a).rposition(|(p, q)| p != q).expect("a first difference has a last");
        x0 = x0.min(first as u32);
        x1 = x1.max(last as u32 + 1);
        y0 = y0.min(y);
        y1 = y + 1;
    }
    if x1 == 0 { (0, 0, 1, 1) } else { (x0, y0, x1, y1) }
}

/// Colours are binned on 5 bits a channel: a bin's key is `r5 << 10 | g5 << 5 | b5`.
const BINS: usize = 1 << 15;
/// A bin's index not looked up yet.
const UNMAPPED: u16 = u16::MAX;

fn bin_of(p: &[u8]) -> usize {
    (usize::from(p[0]) >> 3) << 10 | (usize::from(p[1]) >> 3) << 5 | usize::from(p[2]) >> 3
}

/// A clip's palette (at most 256 colours, by median cut of its colour histogram) and each bin's
/// palette index.
struct Palette {
    rgb: Vec<u8>,
    /// The palette index of each bin: its box's for a bin of the histogram, the nearest colour's
    /// for another (looked up when first met).
    index: Vec<u16>,
}

/// Bins of the histogram that one palette colour stands for.
struct ColourBox {
    bins: Vec<usize>,
    pixels: u64,
}

impl Palette {
    /// Median cut over every pixel of up to 16 frames spread over the clip: the box with the
    /// most pixels times its widest side is split at its pixel median along that side, until
    /// there are 256 boxes or none holds two bins; each box's colour is its pixels' mean. A clip of
    /// at most 256 colours (on 5 bits a channel) keeps them all.
    fn of(frames: &[Frame]) -> Self {
        let mut count = vec![0u64; BINS];
        let mut sum = vec![[0u64; 3]; BINS];
        for i in evenly_spaced(frames.len(), 16) {
            for p in frames[i].rgb.chunks_exact(3) {
                let b = bin_of(p);
                count[b] += 1;
                (0..3).for_each(|c| sum[b][c] += u64::from(p[c]));
            }
        }
        let channel = |bin: usize, c: usize| (bin >> (10 - 5 * c)) & 31;
        let side = |b: &ColourBox, c: usize| {
            let (lo, hi) = b.bins.iter().fold((31, 0), |(lo, hi), &k| (channel(k, c).min(lo), channel(k, c).max(hi)));
            hi - lo
        };
        let bins: Vec<usize> = (0..BINS).filter(|&b| count[b] > 0).collect();
        let mut boxes = vec![ColourBox { pixels: bins.iter().map(|&b| count[b]).sum(), bins }];
        while boxes.len() < 256 {
            let widest = |b: &ColourBox| (0..3).map(|c| side(b, c)).max().unwrap_or(0);
            let Some((i, _)) = boxes
                .iter()
                .enumerate()
                .filter(|(_, b)| b.bins.len() > 1)
                .max_by_key(|(i, b)| (b.pixels * widest(b) as u64, std::cmp::Reverse(*i)))
            else {
                break;
            };
            let mut splitting = boxes.swap_remove(i);
            let axis = (0..3).max_by_key(|&c| (side(&splitting, c), std::cmp::Reverse(c))).expect("three axes");
            splitting.bins.sort_unstable_by_key(|&k| (channel(k, axis), k));
            // The first bin past half the pixels starts the upper half; both halves keep a bin.
            let mut seen = 0;
            let cut = splitting
                .bins
                .iter()
                .position(|&k| {
                    seen += count[k];
                    2 * seen > splitting.pixels
                })
                .unwrap_or(0)
                .clamp(1, splitting.bins.len() - 1);
            let upper = splitting.bins.split_off(cut);
            for half in [splitting.bins, upper] {
                boxes.push(ColourBox { pixels: half.iter().map(|&k| count[k]).sum(), bins: half });
            }
        }
        // Boxes in a fixed order (by their smallest bin), so the bytes never depend on the splits'
        // order in memory.
        boxes.sort_unstable_by_key(|b| b.bins.iter().min().copied());
        let mut rgb = Vec::with_capacity(3 * boxes.len());
        let mut index = vec![UNMAPPED; BINS];
        for (i, b) in boxes.iter().enumerate() {
            let n = b.pixels.max(1);
            rgb.extend((0..3).map(|c| ((b.bins.iter().map(|&k| sum[k][c]).sum::<u64>() + n / 2) / n) as u8));
            b.bins.iter().for_each(|&k| index[k] = i as u16);
        }
        if rgb.is_empty() {
            rgb.extend_from_slice(&[0, 0, 0]);
        }
        Palette { rgb, index }
    }

    /// Each pixel's palette index.
    fn indices(&mut self, frame: &Frame) -> Vec<u8> {
        frame
            .rgb
            .chunks_exact(3)
            .map(|p| {
                let bin = bin_of(p);
                if self.index[bin] == UNMAPPED {
                    self.index[bin] = self.nearest(bin);
                }
                self.index[bin] as u8
            })
            .collect()
    }

    /// The palette colour nearest the centre of `bin`.
    fn nearest(&self, bin: usize) -> u16 {
        let centre = [10, 5, 0].map(|shift| (((bin >> shift) & 31) << 3 | 4) as i32);
        let distance = |c: &[u8]| (0..3).map(|i| (i32::from(c[i]) - centre[i]).pow(2)).sum::<i32>();
        let best = self.rgb.chunks_exact(3).enumerate().min_by_key(|(i, c)| (distance(c), *i));
        best.map_or(0, |(i, _)| i as u16)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn evenly_spaced_takes_first_and_last() {
        assert_eq!(evenly_spaced(5, 12), vec![0, 1, 2, 3, 4]);
        assert_eq!(evenly_spaced(100, 3), vec![0, 50, 99]);
        assert_eq!(evenly_spaced(10, 1), vec![0]);
        assert!(evenly_spaced(10, 0).is_empty());
        let picked = evenly_spaced(241, 12);
        assert_eq!((picked.len(), picked[0], picked[11]), (12, 0, 240));
        assert!(picked.windows(2).all(|w| w[0] < w[1]));
    }

    #[test]
    fn contact_sheet_places_frames_in_reading_order() {
        let colours = [[255, 0, 0], [0, 255, 0], [0, 0, 255]];
        let frames: Vec<Frame> = colours.iter().map(|&c| Frame::filled(4, 3, c).unwrap()).collect();
        let sheet = contact_sheet(&frames, 2, 1, [9, 9, 9]).unwrap();
        assert_eq!((sheet.width(), sheet.height()), (2 * 5 + 1, 2 * 4 + 1));
        assert_eq!(sheet.pixel(0, 0), Some([9, 9, 9]));
        assert_eq!(sheet.pixel(1, 1), Some(colours[0]));
        assert_eq!(sheet.pixel(6, 3), Some(colours[1]));
        assert_eq!(sheet.pixel(4, 7), Some(colours[2]));
        assert_eq!(sheet.pixel(4, 8), Some([9, 9, 9]), "the gap below the last row");
        assert_eq!(sheet.pixel(8, 6), Some([9, 9, 9]), "the empty fourth cell");
        let odd = [frames[0].clone(), Frame::filled(5, 3, [0; 3]).unwrap()];
        assert!(contact_sheet(&odd, 2, 1, [0; 3]).unwrap_err().to_string().contains("frame 1 is 5 x 3"));
    }

    #[test]
    fn frame_refuses_a_buffer_of_another_size() {
        let err = Frame::new(2, 2, vec![0; 11]).unwrap_err().to_string();
        assert!(err.contains("needs 12 RGB bytes, got 11"), "{err}");
        assert!(Frame::new(0, 2, Vec::new()).is_err());
    }

    /// Decoded, the GIF has every frame, at the delay asked, in the very colours (fewer than 256), with
    /// unchanged pixels kept from the frame before.
    #[test]
    fn gif_round_trips() {
        const W: usize = 160;
        const H: usize = 120;
        let mut frames = Vec::new();
        for k in 0..4 {
            let mut rgb = Vec::new();
            for y in 0..H {
                for x in 0..W {
                    let moving = (x / 32) == k && y < 40;
                    // A background of 25 flat patches (fewer colours than the palette holds).
                    let patch = [(x / 32 * 50) as u8, (y / 24 * 50) as u8, 90];
                    rgb.extend_from_slice(&if moving { [250, 40, 30] } else { patch });
                }
            }
            frames.push(Frame::new(W as u32, H as u32, rgb).unwrap());
        }
        let bytes = gif(&frames, 8).unwrap();
        assert_eq!(bytes, gif(&frames, 8).unwrap(), "same frames, same bytes");
        let mut options = gif::DecodeOptions::new();
        options.set_color_output(gif::ColorOutput::RGBA);
        let mut decoder = options.read_info(bytes.as_slice()).unwrap();
        let mut canvas = vec![0u8; W * H * 4];
        let mut decoded = 0;
        while let Some(f) = decoder.read_next_frame().unwrap() {
            assert_eq!(f.delay, 8);
            for y in 0..f.height as usize {
                for x in 0..f.width as usize {
                    let to = 4 * ((f.top as usize + y) * W + f.left as usize + x);
                    canvas[to..to + 4].copy_from_slice(&f.buffer[4 * (y * f.width as usize + x)..][..4]);
                }
            }
            for (p, q) in canvas.chunks_exact(4).zip(frames[decoded].rgb().chunks_exact(3)) {
                let err = (0..3).map(|c| (i32::from(p[c]) - i32::from(q[c])).abs()).max().unwrap();
                assert_eq!(err, 0, "frame {decoded}: decoded {p:?} for {q:?}");
            }
            decoded += 1;
        }
        assert_eq!(decoded, 4);
    }

    #[test]
    fn png_decodes_to_the_frame() {
        let frame = Frame::new(3, 2, (0..18).map(|v| v * 14).collect()).unwrap();
        let bytes = frame.to_png().unwrap();
        let mut reader = png::Decoder::new(std::io::Cursor::new(bytes)).read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        reader.next_frame(&mut buf).unwrap();
        assert_eq!(buf, frame.rgb());
    }
}
