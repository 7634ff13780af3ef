//! Synthetic mono8 camera images of a [`Scene`] for the image front end to track: what a
//! camera with the [`Pinhole`]'s intrinsics and radial distortion sees during one exposure.
//!
//! * **Surfaces** (the wall patches) are opaque rectangles. A textured one shows the seeded
//!   multi-scale value noise of [`crate::perception::texture`] on its own (u, v) metres —
//!   fixed to the wall, lattice scales 1–30 cm — baked once into a mip chain (`mip`) and
//!   sampled trilinearly at the pixel's footprint, so a far or oblique wall blurs instead of
//!   aliasing. A plain one is matt paint: one grey level. A surface seen from behind shows
//!   its unpainted back (plain).
//! * **Features** are small spheres (radius [`RenderOptions::blob_radius_m`], 2 cm) painted
//!   with a soft octant checker fixed to the world (axes from the feature id), so each has
//!   X-junctions to track and moves with the world. A far one grows so that it stays at
//!   least [`RenderOptions::min_blob_radius_px`] (2.5 px) in radius on the image. Features on
//!   a surface seen from behind are not drawn.
//! * **Depth**: per pixel the nearest surface wins, and a blob is drawn only where it is
//!   nearer than what is there (blobs far to near, each depth-tested per pixel), so a blob
//!   hides the wall behind it and a wall hides blobs behind it. Blob edges are
//!   anti-aliased over a pixel.
//! * **Background** (nothing hit): a smooth sky-to-floor gradient of the ray's elevation
//!   in the world (under 0.1 DN/px: no corners), fixed to the world like the rest.
//! * **Lens**: each pixel's undistorted ray is precomputed once (`Pinhole::normalised_from_pixel`);
//!   rendering through it gives the distorted image a real lens gives, so a point is drawn
//!   where [`Pinhole::project`] puts it.
//! * **Motion blur**: the mean of sub-renders at poses interpolated between the exposure's
//!   start and end (camera centre lerped, orientation slerped, at the sub-interval mid
//!   times), one sub-render per [`RenderOptions::blur_step_px`] of the largest image motion,
//!   at most [`RenderOptions::max_blur_samples`]; a still camera renders once.
//! * **Sensor noise**: Gaussian, σ = [`RenderOptions::noise_sigma_dn`], read from a seeded
//!   1024 × 1024 tile at an offset hashed from (frame, camera index): no random draw per
//!   pixel, different per frame and camera, the same for the same inputs.
//!
//! Deterministic: no clock, no threads; the same scene, seed, exposure, frame and camera
//! give the same bytes. Speed: per pixel the rays meet only the surfaces whose projection
//! overlaps the pixel's 16 × 16 tile (a per-frame cull in normalised coordinates), in f32;
//! blobs are rasterised in their screen boxes. Rows are rendered one at a time (all
//! sub-renders of a row, then noise and rounding) so the working set stays in cache.
//! Units: metres, pixels (the centre of pixel (u, v) at (u + 0.5, v + 0.5)), DN.

mod mip;

use nalgebra::{Isometry3, Point3, Rotation3, UnitQuaternion, Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::camera::{MIN_DEPTH_M, Pinhole};
use super::texture::ValueNoise;
use crate::scene::{Scene, Surface, SurfaceTexture};
use mip::MipMap;

/// Tile side for the surface cull, px.
const TILE: usize = 16;
/// Noise tile side (a power of two: offsets wrap with a mask).
const NOISE_SIDE: usize = 1024;
/// The noise tile holds standard normal samples × this, as i8 (±4 σ).
const NOISE_SCALE: f32 = 32.0;
/// Texture lattice scales, m (fine grain to blotches).
const TEXTURE_SCALES_M: [f64; 6] = [0.01, 0.02, 0.04, 0.08, 0.16, 0.30];
/// Background: the grey at the horizon and its change from horizon to zenith, DN.
const BACKGROUND_DN: f32 = 120.0;
const BACKGROUND_SLOPE_DN: f32 = 30.0;
/// The back of a surface, DN.
const BACK_DN: f32 = 90.0;

/// How the images are made (module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderOptions {
    /// The exposure time the caller's [`Exposure`]s span, s (informational: the blur comes
    /// from the exposure's poses).
    pub exposure_s: f64,
    /// Sensor noise, DN (≤ 0 or not finite: none).
    pub noise_sigma_dn: f64,
    /// Sub-renders per exposure at most (at least 1).
    pub max_blur_samples: usize,
    /// One sub-render per this much image motion during the exposure, px.
    pub blur_step_px: f64,
    /// A feature's sphere radius, m.
    pub blob_radius_m: f64,
    /// A far feature's sphere grows to keep at least this radius on the image, px.
    pub min_blob_radius_px: f64,
    /// Texel size of the baked textures, m (a pixel sees 3–5 mm at 1.5 m).
    pub texel_m: f64,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            exposure_s: 0.01,
            noise_sigma_dn: 2.0,
            max_blur_samples: 16,
            blur_step_px: 0.75,
            blob_radius_m: 0.02,
            min_blob_radius_px: 2.5,
            texel_m: 0.0025,
        }
    }
}

/// The camera's motion during one exposure: `camera_from_world` at its start and end.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Exposure {
    pub start: Isometry3<f64>,
    pub end: Isometry3<f64>,
}

impl Exposure {
    /// A still camera.
    pub fn still(camera_from_world: Isometry3<f64>) -> Exposure {
        Exposure {
            start: camera_from_world,
            end: camera_from_world,
        }
    }
}

/// What a pixel shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Hit {
    /// `scene.surfaces[index]`.
    Surface(usize),
    /// The blob of the feature with this id.
    Feature(u64),
}

/// The nearest thing a pixel's ray meets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct SurfacePoint {
    pub point_in_world: Vector3<f64>,
    /// Along the camera's optical axis, m.
    pub depth_m: f64,
    pub what: Hit,
}

enum Paint {
    Plain(f32),
    Textured(MipMap),
}

struct PaintedSurface {
    surface: Surface,
    paint: Paint,
}

struct Blob {
    id: u64,
    position_in_world: Vector3<f64>,
    normal_in_world: Option<Vector3<f64>>,
    /// The checker's axes (columns), world frame.
    axes_in_world: Rotation3<f64>,
    mean_dn: f32,
    contrast_dn: f32,
}

/// The scene's renderer for one camera (module doc).
pub struct Renderer {
    camera: Pinhole,
    width: usize,
    height: usize,
    options: RenderOptions,
    /// Undistorted normalised ray (x, y; z = 1) of each pixel centre, row-major.
    rays: Vec<[f32; 2]>,
    tiles_x: usize,
    tiles_y: usize,
    /// Per tile: the box of its rays (x min, x max, y min, y max) and log2 of a pixel's
    /// linear size in normalised units there (the LOD's lens term).
    tile_bounds: Vec<[f32; 4]>,
    tile_log2_pixel: Vec<f32>,
    surfaces: Vec<PaintedSurface>,
    blobs: Vec<Blob>,
    /// √(fx fy), px.
    focal_px: f64,
    noise: Vec<i8>,
    noise_seed: u64,
}

impl Renderer {
    /// Precomputes the ray table and tiles for `camera`, the surfaces' textures (from their
    /// texture seeds: fixed for the scene) and the noise tile (from `seed`).
    pub fn new(camera: &Pinhole, scene: &Scene, seed: u64, options: RenderOptions) -> Renderer {
        let (width, height) = (camera.width as usize, camera.height as usize);
        let options = RenderOptions {
            max_blur_samples: options.max_blur_samples.max(1),
            blur_step_px: if options.blur_step_px > 0.0 {
                options.blur_step_px
            } else {
                RenderOptions::default().blur_step_px
            },
            noise_sigma_dn: if options.noise_sigma_dn.is_finite() {
                options.noise_sigma_dn.max(0.0)
            } else {
                0.0
            },
            ..options
        };
        let mut rays = Vec::with_capacity(width * height);
        for v in 0..height {
            for u in 0..width {
                let n = camera.normalised_from_pixel(&Vector2::new(u as f64 + 0.5, v as f64 + 0.5));
                rays.push([n.x as f32, n.y as f32]);
            }
        }
        let (tiles_x, tiles_y) = (width.div_ceil(TILE), height.div_ceil(TILE));
        let mut tile_bounds = Vec::with_capacity(tiles_x * tiles_y);
        let mut tile_log2_pixel = Vec::with_capacity(tiles_x * tiles_y);
        for ty in 0..tiles_y {
            for tx in 0..tiles_x {
                let mut b = [
                    f32::INFINITY,
                    f32::NEG_INFINITY,
                    f32::INFINITY,
                    f32::NEG_INFINITY,
                ];
                for v in ty * TILE..((ty + 1) * TILE).min(height) {
                    for u in tx * TILE..((tx + 1) * TILE).min(width) {
                        let [x, y] = rays[v * width + u];
                        b = [b[0].min(x), b[1].max(x), b[2].min(y), b[3].max(y)];
                    }
                }
                tile_bounds.push(b);
                // A pixel's size in normalised units at the tile's centre.
                let centre = Vector2::new(
                    ((tx * TILE + TILE / 2).min(width) as f64).max(0.5),
                    ((ty * TILE + TILE / 2).min(height) as f64).max(0.5),
                );
                let n = |du: f64, dv: f64| {
                    camera.normalised_from_pixel(&(centre + Vector2::new(du, dv)))
                };
                let jx = n(0.5, 0.0) - n(-0.5, 0.0);
                let jy = n(0.0, 0.5) - n(0.0, -0.5);
                let area = (jx.x * jy.y - jx.y * jy.x).abs();
                tile_log2_pixel.push((0.5 * area.log2()) as f32);
            }
        }
        let surfaces = scene
            .surfaces
            .iter()
            .map(|s| PaintedSurface {
                surface: *s,
                paint: paint(s, &options),
            })
            .collect();
        let blobs = scene
            .features
            .iter()
            .map(|f| {
                let h = splitmix64(f.id ^ 0x626c_6f62);
                Blob {
                    id: f.id,
                    position_in_world: f.position_in_world,
                    normal_in_world: f.normal_in_world,
                    axes_in_world: random_rotation(h),
                    mean_dn: 80.0 + (h >> 56) as f32 * (100.0 / 255.0),
                    contrast_dn: 60.0,
                }
            })
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6e6f_6973_6574_696c);
        let noise = (0..NOISE_SIDE * NOISE_SIDE)
            .map(|_| {
                let z: f32 = StandardNormal.sample(&mut rng);
                (z * NOISE_SCALE).round().clamp(-127.0, 127.0) as i8
            })
            .collect();
        Renderer {
            camera: *camera,
            width,
            height,
            options,
            rays,
            tiles_x,
            tiles_y,
            tile_bounds,
            tile_log2_pixel,
            surfaces,
            blobs,
            focal_px: (camera.fx * camera.fy).sqrt(),
            noise,
            noise_seed: seed,
        }
    }

    pub fn options(&self) -> &RenderOptions {
        &self.options
    }

    /// How many sub-renders an exposure gets (module doc).
    pub fn blur_samples(&self, exposure: &Exposure) -> usize {
        if exposure.start == exposure.end {
            return 1;
        }
        let motion_px = self.image_motion_px(exposure);
        ((motion_px / self.options.blur_step_px).ceil() as usize)
            .clamp(1, self.options.max_blur_samples)
    }

    /// Renders the mono8 image seen during `exposure` into `out` (resized to width × height,
    /// row-major); `frame` and `camera_index` select the sensor noise (module doc).
    pub fn render(&self, exposure: &Exposure, frame: u64, camera_index: u8, out: &mut Vec<u8>) {
        let (w, h) = (self.width, self.height);
        let samples = self.blur_samples(exposure);
        let views: Vec<View<'_>> = if samples == 1 && exposure.start == exposure.end {
            vec![self.view(&exposure.start)]
        } else {
            let world_from_start = exposure.start.inverse();
            let world_from_end = exposure.end.inverse();
            (0..samples)
                .map(|i| {
                    let s = (i as f64 + 0.5) / samples as f64;
                    let pose = world_from_start
                        .try_lerp_slerp(&world_from_end, s, 1e-9)
                        .unwrap_or(world_from_start);
                    self.view(&pose.inverse())
                })
                .collect()
        };
        let weight = 1.0 / views.len() as f32;
        let h_noise = splitmix64(
            self.noise_seed ^ splitmix64(frame ^ splitmix64(u64::from(camera_index) + 0x6361)),
        );
        let (ox, oy) = (
            (h_noise as usize) & (NOISE_SIDE - 1),
            ((h_noise >> 32) as usize) & (NOISE_SIDE - 1),
        );
        let noise_gain = self.options.noise_sigma_dn as f32 / NOISE_SCALE;
        out.clear();
        out.resize(w * h, 0);
        let mut colour = vec![0.0f32; w];
        let mut depth = vec![0.0f32; w];
        let mut sum = vec![0.0f32; w];
        for y in 0..h {
            if let [view] = views.as_slice() {
                self.shade_row(view, y, &mut sum, &mut depth);
            } else {
                sum.fill(0.0);
                for view in &views {
                    self.shade_row(view, y, &mut colour, &mut depth);
                    for (s, c) in sum.iter_mut().zip(&colour) {
                        *s += c * weight;
                    }
                }
            }
            let noise_row = &self.noise[((y + oy) & (NOISE_SIDE - 1)) * NOISE_SIDE..][..NOISE_SIDE];
            let row = &mut out[y * w..(y + 1) * w];
            // The tile row from the offset, wrapping: in contiguous pieces (vectorised).
            let mut x = 0;
            while x < w {
                let start = (x + ox) & (NOISE_SIDE - 1);
                let n = (w - x).min(NOISE_SIDE - start);
                for ((o, s), &z) in row[x..x + n]
                    .iter_mut()
                    .zip(&sum[x..x + n])
                    .zip(&noise_row[start..start + n])
                {
                    *o = (s + f32::from(z) * noise_gain + 0.5).clamp(0.0, 255.0) as u8;
                }
                x += n;
            }
        }
    }

    /// What pixel `px` shows from `camera_from_world` (module doc; the pixel centre of
    /// (u, v) is (u + 0.5, v + 0.5)): the nearest surface or blob its ray meets, with the
    /// render's geometry and depth test, or `None` for the background.
    pub(crate) fn surface_point(
        &self,
        camera_from_world: &Isometry3<f64>,
        px: &Vector2<f64>,
    ) -> Option<SurfacePoint> {
        let n = self.camera.normalised_from_pixel(px);
        let ray = Vector3::new(n.x, n.y, 1.0);
        let mut best: Option<(f64, Hit)> = self
            .surface_hit(camera_from_world, &ray)
            .map(|(t, i)| (t, Hit::Surface(i)));
        let view = self.view_blobs(camera_from_world);
        for b in &view {
            let c = b.centre.cast::<f64>();
            let r = f64::from(b.radius_m);
            let dd = ray.norm_squared();
            let cd = c.dot(&ray);
            let rho2 = c.norm_squared() - cd * cd / dd;
            if rho2 >= r * r {
                continue;
            }
            let t = cd / dd - ((r * r - rho2) / dd).sqrt();
            if t > MIN_DEPTH_M && best.is_none_or(|(bt, _)| t < bt) {
                best = Some((t, Hit::Feature(b.id)));
            }
        }
        best.map(|(t, what)| SurfacePoint {
            point_in_world: camera_from_world
                .inverse_transform_point(&Point3::from(ray * t))
                .coords,
            depth_m: t,
            what,
        })
    }

    /// The nearest surface along `ray` (camera frame, z = 1): depth and index.
    fn surface_hit(
        &self,
        camera_from_world: &Isometry3<f64>,
        ray: &Vector3<f64>,
    ) -> Option<(f64, usize)> {
        let mut best: Option<(f64, usize)> = None;
        for (i, s) in self.surfaces.iter().enumerate() {
            let s = &s.surface;
            let rotation = camera_from_world.rotation;
            let c = camera_from_world
                .transform_point(&Point3::from(s.center_in_world))
                .coords;
            let n = rotation * s.normal_in_world.into_inner();
            let nd = n.dot(ray);
            if nd == 0.0 {
                continue;
            }
            let t = n.dot(&c) / nd;
            if t.is_nan() || t <= MIN_DEPTH_M || best.is_some_and(|(bt, _)| t >= bt) {
                continue;
            }
            let local = ray * t - c;
            let a = local.dot(&(rotation * s.u_axis.into_inner()));
            let b = local.dot(&(rotation * s.v_axis.into_inner()));
            if a.abs() <= s.half_size_m[0] && b.abs() <= s.half_size_m[1] {
                best = Some((t, i));
            }
        }
        best
    }

    /// The largest image motion during the exposure, px: of a 5 × 5 grid of pixels (at the
    /// depth of what they show; far away for the background) and of every blob centre in
    /// view, from the start pose to the end pose.
    pub(crate) fn image_motion_px(&self, exposure: &Exposure) -> f64 {
        let start_from_end_world = |p_world: &Vector3<f64>| -> Option<f64> {
            let a = exposure
                .start
                .transform_point(&Point3::from(*p_world))
                .coords;
            let b = exposure.end.transform_point(&Point3::from(*p_world)).coords;
            if a.z < MIN_DEPTH_M || b.z < MIN_DEPTH_M {
                return None;
            }
            let pa = self
                .camera
                .pixel_from_normalised(&Vector2::new(a.x / a.z, a.y / a.z));
            let pb = self
                .camera
                .pixel_from_normalised(&Vector2::new(b.x / b.z, b.y / b.z));
            Some((pa - pb).norm())
        };
        let mut motion: f64 = 0.0;
        let world_from_start = exposure.start.inverse();
        for j in 0..5 {
            for i in 0..5 {
                let px = Vector2::new(
                    (0.02 + i as f64 * 0.24) * self.width as f64,
                    (0.02 + j as f64 * 0.24) * self.height as f64,
                );
                let n = self.camera.normalised_from_pixel(&px);
                let ray = Vector3::new(n.x, n.y, 1.0);
                let depth = self
                    .surface_hit(&exposure.start, &ray)
                    .map_or(1e4, |(t, _)| t);
                let p_world = world_from_start
                    .transform_point(&Point3::from(ray * depth))
                    .coords;
                if let Some(m) = start_from_end_world(&p_world) {
                    motion = motion.max(m);
                }
            }
        }
        for b in &self.blobs {
            let a = exposure
                .start
                .transform_point(&Point3::from(b.position_in_world))
                .coords;
            if a.z > MIN_DEPTH_M
                && self.camera.project(&a).is_some()
                && let Some(m) = start_from_end_world(&b.position_in_world)
            {
                motion = motion.max(m);
            }
        }
        motion
    }

    /// The scene from one pose, prepared for drawing.
    fn view(&self, camera_from_world: &Isometry3<f64>) -> View<'_> {
        let rotation = camera_from_world.rotation;
        let up = rotation * Vector3::z();
        let mut surfaces = Vec::new();
        let mut tile_lists = vec![Vec::new(); self.tiles_x * self.tiles_y];
        for painted in &self.surfaces {
            let s = &painted.surface;
            let c = camera_from_world
                .transform_point(&Point3::from(s.center_in_world))
                .coords;
            let n = rotation * s.normal_in_world.into_inner();
            let u = rotation * s.u_axis.into_inner();
            let v = rotation * s.v_axis.into_inner();
            let [hu, hv] = s.half_size_m;
            let corners = [
                c - u * hu - v * hv,
                c + u * hu - v * hv,
                c + u * hu + v * hv,
                c - u * hu + v * hv,
            ];
            let Some(bounds) = clipped_bounds(&corners) else {
                continue;
            };
            let nc = n.dot(&c);
            if nc == 0.0 {
                continue; // seen edge-on
            }
            let slot = surfaces.len() as u16;
            for (list, tb) in tile_lists.iter_mut().zip(&self.tile_bounds) {
                if tb[0] <= bounds[1]
                    && tb[1] >= bounds[0]
                    && tb[2] <= bounds[3]
                    && tb[3] >= bounds[2]
                {
                    list.push(slot);
                }
            }
            let f = |a: Vector3<f64>| [a.x as f32, a.y as f32, a.z as f32];
            let (texture, lod_offset) = match &painted.paint {
                Paint::Textured(mip) if nc < 0.0 => {
                    (Some(mip), -(nc.abs().log2() as f32) - mip.log2_texel_m)
                }
                _ => (None, 0.0),
            };
            surfaces.push(ViewSurface {
                n: f(n),
                nc: nc as f32,
                u: f(u),
                uc: u.dot(&c) as f32,
                v: f(v),
                vc: v.dot(&c) as f32,
                half: [hu as f32, hv as f32],
                texture,
                plain_dn: match painted.paint {
                    Paint::Plain(dn) if nc < 0.0 => dn,
                    _ => BACK_DN,
                },
                lod_offset,
            });
        }
        View {
            surfaces,
            tile_lists,
            blobs: self.view_blobs(camera_from_world),
            up: [up.x as f32, up.y as f32, up.z as f32],
        }
    }

    /// The blobs in view from `camera_from_world`, far to near (module doc).
    fn view_blobs(&self, camera_from_world: &Isometry3<f64>) -> Vec<ViewBlob> {
        let camera_in_world = camera_from_world.inverse().translation.vector;
        let cam = &self.camera;
        let half_tan_x = f64::from(cam.width) / 2.0 / cam.fx;
        let half_tan_y = f64::from(cam.height) / 2.0 / cam.fy;
        let mut blobs = Vec::new();
        for b in &self.blobs {
            if let Some(normal) = b.normal_in_world
                && normal.dot(&(camera_in_world - b.position_in_world)) <= 0.0
            {
                continue;
            }
            let c = camera_from_world
                .transform_point(&Point3::from(b.position_in_world))
                .coords;
            let radius_m = self
                .options
                .blob_radius_m
                .max(self.options.min_blob_radius_px * c.z / self.focal_px);
            if c.z - radius_m < MIN_DEPTH_M {
                continue;
            }
            let n = Vector2::new(c.x / c.z, c.y / c.z);
            let margin = radius_m / c.z;
            // Beyond 1.5 × the half field of view the distortion polynomial folds back
            // (as in `Pinhole::project`).
            if n.x.abs() > half_tan_x * 1.5 + margin || n.y.abs() > half_tan_y * 1.5 + margin {
                continue;
            }
            let centre_px = cam.pixel_from_normalised(&n);
            let r2 = n.norm_squared();
            let stretch = (1.0 + 3.0 * cam.k1 * r2 + 5.0 * cam.k2 * r2 * r2)
                .abs()
                .max((1.0 + cam.k1 * r2 + cam.k2 * r2 * r2).abs())
                .max(1.0);
            let reach_px = cam.fx.max(cam.fy) * margin * stretch * 1.2 + 2.0;
            let x0 = (centre_px.x - reach_px).floor().max(0.0);
            let x1 = (centre_px.x + reach_px).ceil().min(self.width as f64);
            let y0 = (centre_px.y - reach_px).floor().max(0.0);
            let y1 = (centre_px.y + reach_px).ceil().min(self.height as f64);
            if x0 >= x1 || y0 >= y1 {
                continue;
            }
            let axes = camera_from_world.rotation.to_rotation_matrix() * b.axes_in_world;
            let m = axes.matrix();
            blobs.push(ViewBlob {
                id: b.id,
                centre: Vector3::new(c.x as f32, c.y as f32, c.z as f32),
                radius_m: radius_m as f32,
                pixel_m: (c.z / self.focal_px) as f32,
                axes: std::array::from_fn(|k| {
                    [m[(0, k)] as f32, m[(1, k)] as f32, m[(2, k)] as f32]
                }),
                mean_dn: b.mean_dn,
                contrast_dn: b.contrast_dn,
                x: [x0 as usize, x1 as usize],
                y: [y0 as usize, y1 as usize],
            });
        }
        blobs.sort_by(|a, b| b.centre.z.total_cmp(&a.centre.z).then(a.id.cmp(&b.id)));
        blobs
    }

    /// Row `y` of one view: grey levels into `colour`, depth along z into `depth`
    /// (infinite for the background).
    fn shade_row(&self, view: &View<'_>, y: usize, colour: &mut [f32], depth: &mut [f32]) {
        let w = self.width;
        let rays = &self.rays[y * w..(y + 1) * w];
        let ty = y / TILE;
        for tx in 0..self.tiles_x {
            let tile = ty * self.tiles_x + tx;
            let list = &view.tile_lists[tile];
            let log2_pixel = self.tile_log2_pixel[tile];
            let xs = tx * TILE..((tx + 1) * TILE).min(w);
            if list.is_empty() {
                // Background only (the common case above and below the walls).
                for x in xs {
                    let [rx, ry] = rays[x];
                    let up = view.up[0] * rx + view.up[1] * ry + view.up[2];
                    let elevation = up / (rx * rx + ry * ry + 1.0).sqrt();
                    colour[x] = BACKGROUND_DN + BACKGROUND_SLOPE_DN * elevation;
                    depth[x] = f32::INFINITY;
                }
                continue;
            }
            if let [slot] = list.as_slice() {
                // One candidate (most tiles): its hit or the background.
                let s = &view.surfaces[*slot as usize];
                let min_t = MIN_DEPTH_M as f32;
                // The intersections first, branch-free (vectorised), then the shading.
                let mut hit = [[0.0f32; 3]; TILE];
                for (h, &[rx, ry]) in hit.iter_mut().zip(&rays[xs.clone()]) {
                    let nd = s.n[0] * rx + s.n[1] * ry + s.n[2];
                    let t = s.nc / nd;
                    let a = t * (s.u[0] * rx + s.u[1] * ry + s.u[2]) - s.uc;
                    let b = t * (s.v[0] * rx + s.v[1] * ry + s.v[2]) - s.vc;
                    *h = [t, a, b];
                }
                for (x, &[t, a, b]) in xs.zip(&hit) {
                    let [rx, ry] = rays[x];
                    if t > min_t && a.abs() <= s.half[0] && b.abs() <= s.half[1] {
                        colour[x] = if let Some(mip) = s.texture {
                            let lod = 2.0 * log2_approx(t) + log2_pixel + s.lod_offset;
                            mip.sample(a, b, lod)
                        } else {
                            s.plain_dn
                        };
                        depth[x] = t;
                    } else {
                        let up = view.up[0] * rx + view.up[1] * ry + view.up[2];
                        let elevation = up / (rx * rx + ry * ry + 1.0).sqrt();
                        colour[x] = BACKGROUND_DN + BACKGROUND_SLOPE_DN * elevation;
                        depth[x] = f32::INFINITY;
                    }
                }
                continue;
            }
            for x in xs {
                let [rx, ry] = rays[x];
                let mut best_t = f32::INFINITY;
                let mut best: Option<(usize, f32, f32)> = None;
                for &slot in list {
                    let s = &view.surfaces[slot as usize];
                    let nd = s.n[0] * rx + s.n[1] * ry + s.n[2];
                    let t = s.nc / nd;
                    if !(t > MIN_DEPTH_M as f32 && t < best_t) {
                        continue;
                    }
                    let a = t * (s.u[0] * rx + s.u[1] * ry + s.u[2]) - s.uc;
                    let b = t * (s.v[0] * rx + s.v[1] * ry + s.v[2]) - s.vc;
                    if a.abs() <= s.half[0] && b.abs() <= s.half[1] {
                        best_t = t;
                        best = Some((slot as usize, a, b));
                    }
                }
                colour[x] = match best {
                    Some((slot, a, b)) => {
                        let s = &view.surfaces[slot];
                        match s.texture {
                            Some(mip) => {
                                // Footprint t · pixel / |n·d| = t² · pixel / |n·c| (module doc of mip).
                                let lod = 2.0 * log2_approx(best_t) + log2_pixel + s.lod_offset;
                                mip.sample(a, b, lod)
                            }
                            None => s.plain_dn,
                        }
                    }
                    None => {
                        let up = view.up[0] * rx + view.up[1] * ry + view.up[2];
                        let elevation = up / (rx * rx + ry * ry + 1.0).sqrt();
                        BACKGROUND_DN + BACKGROUND_SLOPE_DN * elevation
                    }
                };
                depth[x] = best_t;
            }
        }
        for b in &view.blobs {
            if y < b.y[0] || y >= b.y[1] {
                continue;
            }
            let c = b.centre;
            let c2 = c.norm_squared();
            let r = b.radius_m;
            let reach = r + b.pixel_m;
            for x in b.x[0]..b.x[1] {
                let [rx, ry] = rays[x];
                let dd = rx * rx + ry * ry + 1.0;
                let cd = c.x * rx + c.y * ry + c.z;
                let rho2 = c2 - cd * cd / dd;
                if rho2 >= reach * reach {
                    continue;
                }
                let rho = rho2.max(0.0).sqrt();
                let coverage = ((r - rho) / b.pixel_m + 0.5).clamp(0.0, 1.0);
                if coverage <= 0.0 {
                    continue;
                }
                let tc = cd / dd;
                let t = if rho < r {
                    tc - ((r * r - rho2) / dd).sqrt()
                } else {
                    tc
                };
                if t >= depth[x] {
                    continue;
                }
                // The point on the sphere relative to its centre, on the checker's axes.
                let p = [t * rx - c.x, t * ry - c.y, t - c.z];
                let mut s = 1.0f32;
                for axis in &b.axes {
                    let along = p[0] * axis[0] + p[1] * axis[1] + p[2] * axis[2];
                    s *= (along / b.pixel_m).clamp(-1.0, 1.0);
                }
                let shade = b.mean_dn + b.contrast_dn * s;
                colour[x] += coverage * (shade - colour[x]);
                if coverage >= 0.5 {
                    depth[x] = t;
                }
            }
        }
    }
}

/// The scene from one pose (camera frame, f32).
struct View<'a> {
    surfaces: Vec<ViewSurface<'a>>,
    /// Per tile, the surfaces (slots in `surfaces`) whose projection may cover it.
    tile_lists: Vec<Vec<u16>>,
    blobs: Vec<ViewBlob>,
    /// The world's up in the camera frame.
    up: [f32; 3],
}

struct ViewSurface<'a> {
    /// Normal, u and v axes in the camera frame and their dot products with the centre.
    n: [f32; 3],
    nc: f32,
    u: [f32; 3],
    uc: f32,
    v: [f32; 3],
    vc: f32,
    half: [f32; 2],
    /// The texture if seen from the front, else the grey.
    texture: Option<&'a MipMap>,
    plain_dn: f32,
    /// −log2(|n·c| · texel): the LOD's per-surface term.
    lod_offset: f32,
}

struct ViewBlob {
    id: u64,
    centre: Vector3<f32>,
    radius_m: f32,
    /// A pixel's size at the blob's depth, m.
    pixel_m: f32,
    axes: [[f32; 3]; 3],
    mean_dn: f32,
    contrast_dn: f32,
    /// The screen box, px (end exclusive).
    x: [usize; 2],
    y: [usize; 2],
}

/// The box (x min, x max, y min, y max) in normalised coordinates of a polygon (camera
/// frame) clipped to z ≥ MIN_DEPTH_M; `None` if nothing is left.
fn clipped_bounds(corners: &[Vector3<f64>]) -> Option<[f32; 4]> {
    let mut b = [
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    ];
    let mut any = false;
    let mut add = |p: &Vector3<f64>| {
        let (x, y) = (p.x / p.z, p.y / p.z);
        b = [b[0].min(x), b[1].max(x), b[2].min(y), b[3].max(y)];
        any = true;
    };
    // Sutherland–Hodgman against one plane: keep the inside vertices and the crossings.
    for (i, a) in corners.iter().enumerate() {
        let next = &corners[(i + 1) % corners.len()];
        if a.z >= MIN_DEPTH_M {
            add(a);
        }
        if (a.z >= MIN_DEPTH_M) != (next.z >= MIN_DEPTH_M) {
            let s = (MIN_DEPTH_M - a.z) / (next.z - a.z);
            add(&(a + (next - a) * s));
        }
    }
    any.then(|| b.map(|x| x as f32))
}

/// A surface's paint: the baked texture, or a plain grey from its seed.
fn paint(s: &Surface, options: &RenderOptions) -> Paint {
    match s.texture {
        SurfaceTexture::Plain => Paint::Plain(130.0 + (s.texture_seed >> 58) as f32),
        SurfaceTexture::Textured => {
            let noise = ValueNoise::new(s.texture_seed, &TEXTURE_SCALES_M, 0.0, 1.0);
            // Value noise summed over octaves is nearly Gaussian with σ ≈ 0.2; a tanh
            // stretch turns it into blotches with edges (more corners), spanning ~20–235 DN.
            Paint::Textured(MipMap::bake(&noise, s.half_size_m, options.texel_m, |x| {
                128.0 + 108.0 * (x * 5.0).tanh()
            }))
        }
    }
}

/// A rotation from 64 hashed bits (uniform enough for a checker's orientation).
fn random_rotation(h: u64) -> Rotation3<f64> {
    let unit = |k: u32| ((h.rotate_left(k * 21) >> 43) as f64) / (1u64 << 21) as f64;
    let (u1, u2, u3) = (unit(0), unit(1), unit(2));
    let tau = std::f64::consts::TAU;
    let q = nalgebra::Quaternion::new(
        (1.0 - u1).sqrt() * (tau * u2).sin(),
        (1.0 - u1).sqrt() * (tau * u2).cos(),
        u1.sqrt() * (tau * u3).sin(),
        u1.sqrt() * (tau * u3).cos(),
    );
    UnitQuaternion::from_quaternion(q).to_rotation_matrix()
}

/// log2 from the float's bits: piecewise linear between powers of two (continuous,
/// monotone, within 0.09 of log2), enough for a level of detail.
#[inline]
fn log2_approx(x: f32) -> f32 {
    x.to_bits() as f32 * (1.0 / (1u32 << 23) as f32) - 127.0
}

fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests;
