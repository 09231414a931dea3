//! A frame's passes read back from the device and averaged: per pixel the covered samples' radiance, the
//! background where a sample saw nothing.

use std::sync::mpsc;

use super::device::render_error;
use super::draw_order::Region;
use super::{RADIANCE_SCALE, Renderer, UNCOVERED};
use crate::Result;

impl Renderer {
    /// Maps the readback buffer's `passes` images of `region` (rows of `row_bytes`, images of
    /// `pass_bytes`) and averages them into `radiance`, which holds the background.
    pub(super) fn read_back(
        &mut self,
        passes: usize,
        region: &Region,
        row_bytes: u32,
        pass_bytes: u64,
        radiance: &mut [f32],
    ) -> Result<()> {
        let w = self.camera.width as usize;
        let used = passes as u64 * pass_bytes;
        let (sender, receiver) = mpsc::channel();
        self.readback.map_async(wgpu::MapMode::Read, ..used, move |result| {
            // The receiver lives until the poll below returns; a failed send changes nothing.
            let _ = sender.send(result);
        });
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| render_error(format!("the device did not finish the frame: {e}")))?;
        receiver
            .recv()
            .map_err(|_| render_error("the readback was never answered"))?
            .map_err(|e| render_error(format!("readback failed: {e}")))?;
        {
            let view = self
                .readback
                .get_mapped_range(..used)
                .map_err(|e| render_error(format!("readback is not mapped: {e}")))?;
            let (rw, rh) = (region.width() as usize, region.height() as usize);
            // Per pixel of the region: the sum of the covered samples' radiance, and how many samples
            // nothing covered.
            self.sums.clear();
            self.sums.resize(rw * rh, 0.0);
            self.uncovered.clear();
            self.uncovered.resize(rw * rh, 0);
            let inv = 1.0 / RADIANCE_SCALE;
            self.texels.clear();
            self.texels.resize(rw, 0);
            let texels = &mut self.texels;
            for image in view.chunks_exact(pass_bytes as usize) {
                let rows = image.chunks_exact(row_bytes as usize);
                for ((row, sums), misses) in
                    rows.zip(self.sums.chunks_exact_mut(rw)).zip(self.uncovered.chunks_exact_mut(rw))
                {
                    // The row's texels first, then branch-free sums over equal slices (both loops
                    // vectorise); adding 0 for an uncovered sample leaves the sum's bits as they were.
                    for (t, bytes) in texels.iter_mut().zip(row[..2 * rw].chunks_exact(2)) {
                        *t = u16::from_le_bytes([bytes[0], bytes[1]]);
                    }
                    for ((&v, sum), miss) in texels.iter().zip(sums.iter_mut()).zip(misses.iter_mut()) {
                        let covered = v != UNCOVERED;
                        *sum += if covered { f32::from(v) * inv } else { 0.0 };
                        *miss += u8::from(!covered);
                    }
                }
            }
            let n = passes as f32;
            let (x0, y0) = (region.x0 as usize, region.y0 as usize);
            for (j, (sums, misses)) in
                self.sums.chunks_exact(rw).zip(self.uncovered.chunks_exact(rw)).enumerate()
            {
                let start = (y0 + j) * w + x0;
                let out = &mut radiance[start..start + rw];
                let bg = &self.background[start..start + rw];
                for (((o, &sum), &miss), &b) in out.iter_mut().zip(sums).zip(misses).zip(bg) {
                    *o = (sum + f32::from(miss) * b) / n;
                }
            }
            debug_assert_eq!(radiance.len(), w * self.camera.height as usize);
        }
        self.readback.unmap();
        if let Some(e) = self.errors.lock().ok().and_then(|mut list| list.drain(..).next()) {
            return Err(render_error(format!("the device reported an error: {e}")));
        }
        Ok(())
    }
}
