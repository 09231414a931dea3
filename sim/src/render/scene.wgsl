// millpose renderer: the target's printed faces, its markers' black cells, and the flange, spindle and tool
// as meshes in the target frame, projected through the core's camera model (pinhole, skew and
// Brown-Conrady distortion, the same formulas) in the vertex shader, so a rendered point lands where the
// core projects it. The meshes are tessellated finely enough that distortion bends their edges by far
// less than 0.01 px between vertices.
//
// A frame is several passes, each with its own sub-pixel jitter and time in the exposure; the CPU averages
// them, which area-samples every pixel (and blurs the motion during the exposure). Within a pass surfaces
// are drawn far to near (painter's order, sorted on the CPU), each fragment writing its radiance in fixed
// point (1 / 32768); pixels nothing covers keep the clear value 65535 and take the static background.

struct Pass {
    // camera_from_target, columns (rotation, translation)
    pose: mat4x4<f32>,
    // fx, fy, cx, cy
    intrinsics: vec4<f32>,
    // skew, k1, k2, p1
    distortion_a: vec4<f32>,
    // p2, k3, width, height
    distortion_b: vec4<f32>,
    // jitter x, jitter y (pixels), near plane (m), unused
    jitter: vec4<f32>,
    // direction towards the light in the target frame; ambient share in w
    light: vec4<f32>,
    // per-face gain (lighting differences and exposure), four per vector
    face_gain: array<vec4<f32>, 16>,
};

@group(0) @binding(0) var<uniform> pass_: Pass;

struct VertexIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    // albedo, face index (bit-cast u32; 0xffff: not a face, shaded per vertex), 0, 0
    @location(2) material: vec4<f32>,
};

struct VertexOut {
    @builtin(position) position: vec4<f32>,
    @location(0) radiance: f32,
};

fn face_gain(face: u32) -> f32 {
    let v = pass_.face_gain[face / 4u];
    return v[face % 4u];
}

@vertex
fn project(v: VertexIn) -> VertexOut {
    var out: VertexOut;
    let m = pass_.pose;
    let p = (m * vec4<f32>(v.position, 1.0)).xyz;
    let n_cam = (m * vec4<f32>(v.normal, 0.0)).xyz;
    let face = bitcast<u32>(v.material.y);
    let near = pass_.jitter.z;
    // Flat facets seen from behind, and anything behind the near plane, collapse to a point (no fragments).
    if p.z < near || dot(n_cam, p) >= 0.0 {
        out.position = vec4<f32>(2.0, 2.0, 0.0, 1.0);
        out.radiance = 0.0;
        return out;
    }
    let x = p.x / p.z;
    let y = p.y / p.z;
    let k = pass_.distortion_a;
    let kb = pass_.distortion_b;
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (k.y + r2 * (k.z + r2 * kb.y));
    let xd = x * radial + 2.0 * k.w * x * y + kb.x * (r2 + 2.0 * x * x);
    let yd = y * radial + k.w * (r2 + 2.0 * y * y) + 2.0 * kb.x * x * y;
    let f = pass_.intrinsics;
    // OpenCV pixel (centres at integers), then the framebuffer (centres at +0.5) and NDC (y up).
    let u = f.x * xd + k.x * yd + f.z + pass_.jitter.x + 0.5;
    let w = f.y * yd + f.w + pass_.jitter.y + 0.5;
    out.position = vec4<f32>(2.0 * u / kb.z - 1.0, 1.0 - 2.0 * w / kb.w, 0.5, 1.0);
    // Lambert on the (flat or per-vertex) normal with an ambient floor.
    let lambert = pass_.light.w + (1.0 - pass_.light.w) * max(dot(v.normal, pass_.light.xyz), 0.0);
    var gain = 1.0;
    if face != 0xffffu {
        gain = face_gain(face);
    } else {
        gain = face_gain(63u);
    }
    out.radiance = v.material.x * lambert * gain;
    return out;
}

@fragment
fn radiance(v: VertexOut) -> @location(0) u32 {
    return u32(clamp(v.radiance * 32768.0 + 0.5, 0.0, 65534.0));
}

// Before a pass draws the scene, one triangle over the whole target fills the pass's scissor rectangle (the
// frame's region) with the "nothing here" value: on the CPU rasterisers that costs the region's pixels
// only, where clearing the attachment would fill all of it.
@vertex
fn cover(@builtin(vertex_index) i: u32) -> @builtin(position) vec4<f32> {
    let x = select(-1.0, 3.0, i == 1u);
    let y = select(-1.0, 3.0, i == 2u);
    return vec4<f32>(x, y, 0.5, 1.0);
}

@fragment
fn uncovered() -> @location(0) u32 {
    return 65535u;
}
