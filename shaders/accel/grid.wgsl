// Traversal of the uniform grid (src/accel/grid.rs), one ray per invocation: a 3D-DDA
// (Amanatides & Woo 1987). The ray is clipped to the grid box; the walk starts in the cell holding
// the entry point (the origin, for a ray starting inside), clamped to valid indices, and steps to
// the neighbour across whichever cell face the ray leaves through first (the smallest of the
// per-axis distances t_next to the next boundary, recomputed from the boundary's index so that
// no error accumulates over a long walk).
//
// A primitive is listed in every cell it overlaps, so a hit found in one cell may lie in a later
// one, where another primitive could be nearer: the closest hit so far is kept, and the walk ends
// only once it lies inside the current cell (hit.t <= the cell's exit, widened by SLAB_ROBUST),
// or the ray leaves the grid. The same test ends the walk at t_max. No stack: STACK_SIZE is 1.
//
// Bounded loop: each axis index moves one way, at most n - 1 times before the ray leaves the grid,
// so a ray crosses at most nx + ny + nz - 2 cells, and the loop runs at most nx + ny + nz times
// (MAX_AXIS = 8192 per axis keeps this far below llvmpipe's ~65,535 iterations).
//
// Needs ray.wgsl, `closer` from trace.wgsl, and from the prelude `nodes`, `refs` and `accel`.

// The grid's frame, kept in sync with src/accel/grid.rs GpuGridHeader. Boundary i along axis a
// is min[a] + i * cell[a]; max is min + n * cell, rounded up.
struct GridHeader {
    min: vec3<f32>,
    nx: u32,
    max: vec3<f32>,
    ny: u32,
    cell: vec3<f32>,
    nz: u32,
    inv_cell: vec3<f32>,
    cells: u32,
}

// `nodes` holds the cells' offsets (cells + 1 of them): cell c's slots are
// refs[nodes[c] .. nodes[c + 1]], cells numbered x fastest, then y, then z.
alias AccelNode = u32;
alias AccelHeader = GridHeader;

// Distances along the ray to the boundaries with indices `b`; MISS on axes the ray does not move
// along (a zero component, which safe_inverse turned into a huge inverse).
fn grid_next(b: vec3<u32>, o: vec3<f32>, inv_d: vec3<f32>, still: vec3<bool>) -> vec3<f32> {
    let t = (accel.min + vec3<f32>(b) * accel.cell - o) * inv_d;
    return select(t, vec3<f32>(MISS), still);
}

// ANY_HIT turns the closest-hit walk into an any-hit one: it returns at the first primitive
// nearer than t_max. The two queries share this one walk so that they cannot drift apart.
fn grid_walk(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, hit_in: Hit, any_hit: bool) -> Hit {
    var hit = hit_in;
    let span = slab_interval(accel.min, accel.max, o, inv_d, hit.t);
    // Written so that a NaN interval counts as a miss.
    if !(span.x <= span.y) {
        return hit;
    }
    let res = vec3<u32>(accel.nx, accel.ny, accel.nz);
    let p = o + d * span.x;
    // Clamped in f32 before the conversion, which is undefined out of range.
    let start = clamp(floor((p - accel.min) * accel.inv_cell), vec3<f32>(0.0), vec3<f32>(res - 1u));
    var c = vec3<u32>(start);
    // Same sign convention as safe_inverse: -0 moves forward.
    let forward = d >= vec3<f32>(0.0);
    let still = abs(d) < vec3<f32>(1e-20);
    let ahead = select(vec3<u32>(0u), vec3<u32>(1u), forward);
    var t_next = grid_next(c + ahead, o, inv_d, still);
    let bound = accel.nx + accel.ny + accel.nz;
    for (var i = 0u; i < bound; i++) {
        // #if COST
        cost_steps += 1u;
        // #endif
        let cell = c.x + accel.nx * (c.y + accel.ny * c.z);
        let last = nodes[cell + 1u];
        for (var r = nodes[cell]; r < last; r++) {
            let slot = refs[r];
            if closer(slot, o, d, &hit) && any_hit {
                return hit;
            }
        }
        let t_exit = min(t_next.x, min(t_next.y, t_next.z));
        if hit.t <= t_exit * SLAB_ROBUST {
            return hit;
        }
        // One axis per step, x before y before z on ties.
        let x = t_next.x == t_exit;
        let y = !x && t_next.y == t_exit;
        let axis = vec3<bool>(x, y, !x && !y);
        // Stepping below 0 wraps around to a huge u32, past the end like stepping above n - 1.
        c = select(c, select(c - 1u, c + 1u, forward), axis);
        if any(c >= res) {
            return hit;
        }
        t_next = grid_next(c + ahead, o, inv_d, still);
    }
    return hit;
}

// Nothing to copy ahead of control flow (bvh.wgsl says why the BVH does).
fn accel_prologue() {}

fn accel_trace(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, hit: Hit) -> Hit {
    return grid_walk(o, d, inv_d, hit, false);
}

fn accel_occluded(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, t_max: f32) -> bool {
    return grid_walk(o, d, inv_d, Hit(t_max, NO_HIT), true).slot != NO_HIT;
}
