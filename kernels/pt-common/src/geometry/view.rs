//! A geometry chunk's payload viewed in place (`GeometryChunk`: checked once, then read),
//! the accelerators a view searches through (a small chunk's table, a one-chunk scene's
//! wide BVH), and `CheckedChunks`, which checks each chunk once per kernel and builds them.

use super::format::*;
use super::small_table::*;
use super::wide::WideBvh;
use glam::Vec3;

/// A geometry chunk payload, checked and viewed in place.
#[derive(Clone, Copy, Debug)]
pub struct GeometryChunk<'a> {
    /// The header.
    pub header: &'a GeomHeader,
    /// BVH nodes.
    pub nodes: &'a [BvhNode],
    /// Vertex positions.
    pub vertices: &'a [[f32; 3]],
    /// Triangles.
    pub tris: &'a [TriGeom],
    /// Where each material's run of triangles starts, ascending from triangle 0.
    pub material_runs: &'a [MaterialRun],
    /// Each triangle's attribute record, when only some have one; else empty.
    pub attr_index: &'a [u32],
    /// Attributes.
    pub attrs: &'a [TriAttr],
    /// The chunk's triangles as a [`SmallChunkTable`], searched instead of the BVH; only for
    /// chunks of at most [`SMALL_CHUNK_TRIANGLES`] ([`GeometryChunk::with_table`]).
    pub table: Option<&'a SmallChunkTable>,
    /// The chunk's eight-wide BVH, searched instead of the binary one when there is no
    /// table; only in scenes of one geometry chunk ([`GeometryChunk::with_wide`]).
    pub wide: Option<&'a WideBvh>,
}

impl<'a> GeometryChunk<'a> {
    /// Views a payload, checking magic, version, sizes and index ranges.
    pub fn parse(payload: &'a [u8]) -> Result<Self, String> {
        let (chunk, at) = Self::sections(payload)?;
        let GeometryChunk {
            header,
            nodes,
            vertices,
            tris,
            material_runs,
            attr_index,
            attrs,
            table: _,
            wide: _,
        } = chunk;
        if at != payload.len() {
            return Err(format!(
                "geometry chunk has {} trailing bytes",
                payload.len() - at
            ));
        }
        if nodes.is_empty() != tris.is_empty() {
            return Err(
                "geometry chunk has triangles but no BVH, or a BVH but no triangles".into(),
            );
        }
        if vertices.len() > MAX_VERTICES {
            return Err(format!(
                "geometry chunk has {} vertices (at most {MAX_VERTICES})",
                vertices.len()
            ));
        }
        let runs_ascend = material_runs.windows(2).all(|w| w[0].first < w[1].first);
        let runs_cover = match (material_runs.first(), material_runs.last()) {
            (Some(first), Some(last)) => first.first == 0 && (last.first as usize) < tris.len(),
            _ => tris.is_empty(),
        };
        if !(runs_ascend && runs_cover) {
            return Err(format!(
                "geometry chunk of {} triangles has material runs that do not start at \
                 triangle 0 and ascend within the triangles",
                tris.len()
            ));
        }
        let (t, i, a) = (tris.len(), attr_index.len(), attrs.len());
        if !(i == t || (i == 0 && (a == 0 || a == t))) {
            return Err(format!(
                "geometry chunk of {t} triangles has {i} attribute index entries and {a} \
                 attribute records (the index has one entry per triangle, or without it there \
                 is one record per triangle or none)"
            ));
        }
        let frame = [header.bvh_origin, header.bvh_scale].concat();
        if frame.iter().any(|v| !v.is_finite()) || header.bvh_scale.iter().any(|&s| s < 0.0) {
            return Err(format!(
                "geometry chunk BVH frame {frame:?} is not finite and positive"
            ));
        }
        // The fast checks below answer only yes or no; the loops after them find the
        // culprit for the message.
        if !links_in_range(nodes, tris.len()) {
            // Counts fit in u32 (the header's fields are u32), so the fast check's
            // arithmetic names the same node.
            let (len, tri_count) = (nodes.len() as u32, tris.len() as u32);
            if let Some(i) = (0..len)
                .zip(nodes)
                .position(|(i, n)| !link_in_range(i, n, len, tri_count))
            {
                return Err(format!("geometry chunk BVH node {i} points out of range"));
            }
        }
        if !indices_in_range(tris, vertices.len(), attr_index, attrs.len()) {
            if let Some(a) = attr_index
                .iter()
                .find(|&&a| a != NO_ATTR && a as usize >= attrs.len())
            {
                return Err(format!(
                    "geometry chunk triangle attribute index {a} out of range"
                ));
            }
            if let Some(i) = tris
                .iter()
                .flat_map(|t| t.v())
                .find(|&i| i as usize >= vertices.len())
            {
                return Err(format!(
                    "geometry chunk triangle vertex index {i} out of range ({} vertices)",
                    vertices.len()
                ));
            }
        }
        Ok(chunk)
    }

    /// Views a payload checking only its header and section sizes, not the BVH's indices:
    /// for callers that must not touch every page up front (a bad index is then a bounds
    /// panic, never undefined behaviour).
    pub fn parse_lazy(payload: &'a [u8]) -> Result<Self, String> {
        Self::sections(payload).map(|(chunk, _)| chunk)
    }

    /// The header (magic and version checked) and the sections it sizes, with the offset
    /// where the last one ends.
    pub(super) fn sections(payload: &'a [u8]) -> Result<(Self, usize), String> {
        let mut at = 0;
        let header: &GeomHeader = &section::<GeomHeader>(payload, &mut at, 1, "header")?[0];
        if header.magic != GEOM_MAGIC || header.version != GEOM_VERSION {
            return Err(format!(
                "not a geometry chunk of version {GEOM_VERSION} (magic {:08x}, version {})",
                header.magic, header.version
            ));
        }
        let nodes = section::<BvhNode>(payload, &mut at, header.node_count as usize, "BVH nodes")?;
        let vertices =
            section::<[f32; 3]>(payload, &mut at, header.vertex_count as usize, "vertices")?;
        let tris = section::<TriGeom>(payload, &mut at, header.tri_count as usize, "triangles")?;
        let material_runs = section::<MaterialRun>(
            payload,
            &mut at,
            header.material_run_count as usize,
            "material runs",
        )?;
        let attr_index = section::<u32>(
            payload,
            &mut at,
            header.attr_index_count as usize,
            "attribute index entries",
        )?;
        let attrs = section::<TriAttr>(payload, &mut at, header.attr_count as usize, "attributes")?;
        let chunk = GeometryChunk {
            header,
            nodes,
            vertices,
            tris,
            material_runs,
            attr_index,
            attrs,
            table: None,
            wide: None,
        };
        Ok((chunk, at))
    }

    /// Triangle `tri`'s attributes, if it has any (see the module docs for where they are).
    #[inline]
    pub fn attr(&self, tri: u32) -> Option<&TriAttr> {
        if self.attr_index.is_empty() {
            self.attrs.get(tri as usize)
        } else {
            self.attrs.get(*self.attr_index.get(tri as usize)? as usize)
        }
    }

    /// Triangle `tri`'s material: that of the last run starting at or before it.
    #[inline]
    pub fn material(&self, tri: u32) -> u32 {
        self.material_span(tri).2
    }

    /// The run of triangles that holds `tri`: its first triangle, the first triangle after
    /// it (`u32::MAX` after the last run), and their material. A caller with many triangles
    /// to look up, often of one run, checks the span before searching again.
    #[inline]
    pub fn material_span(&self, tri: u32) -> (u32, u32, u32) {
        let next = self.material_runs.partition_point(|r| r.first <= tri);
        let run = &self.material_runs[next.saturating_sub(1)];
        let end = self.material_runs.get(next).map_or(u32::MAX, |r| r.first);
        (run.first, end, run.material)
    }

    /// Triangle `tri`'s corner 0 and edges.
    #[inline(always)]
    pub fn corners(&self, tri: &TriGeom) -> Corners {
        let [v0, v1, v2] = tri.v();
        let p0 = Vec3::from(self.vertices[v0 as usize]);
        Corners {
            p0,
            e1: Vec3::from(self.vertices[v1 as usize]) - p0,
            e2: Vec3::from(self.vertices[v2 as usize]) - p0,
        }
    }

    /// Triangle `tri`'s corner 0 and edges for a hit record: from the wide BVH's stored
    /// corners where there is one (the search has just read them, while the triangle and
    /// its vertices may be out of cache), else from the vertices. The same numbers.
    #[inline(always)]
    pub fn hit_corners(&self, tri: u32) -> Corners {
        match self.wide.and_then(|w| w.corners(tri)) {
            Some(c) => *c,
            None => self.corners(&self.tris[tri as usize]),
        }
    }

    /// This view searching `table` (built from this chunk by [`SmallChunkTable::of`])
    /// instead of the BVH.
    pub fn with_table(self, table: Option<&'a SmallChunkTable>) -> GeometryChunk<'a> {
        GeometryChunk { table, ..self }
    }

    /// This view searching `wide` (built from this chunk by [`WideBvh::of`]) instead of the
    /// binary BVH, unless it has a table.
    pub fn with_wide(self, wide: Option<&'a WideBvh>) -> GeometryChunk<'a> {
        GeometryChunk { wide, ..self }
    }

    /// The frame the node boxes are quantized in.
    #[inline]
    pub fn frame(&self) -> BvhFrame {
        BvhFrame::of(self.header)
    }

    /// The cell's bounds.
    #[inline]
    pub fn cell(&self) -> (Vec3, Vec3) {
        (
            Vec3::from(self.header.cell_min),
            Vec3::from(self.header.cell_max),
        )
    }
}

/// Checks each chunk's structure once per kernel instance, then views it without checking.
///
/// The runtime verifies a chunk's bytes against its checksum on every read, so a chunk that
/// passed [`GeometryChunk::parse`] once is the same bytes when it comes back after eviction;
/// re-checking its whole BVH on every task would cost more than the task for small batches.
pub struct CheckedChunks {
    checked: Vec<std::sync::atomic::AtomicBool>,
    tables: Vec<std::sync::OnceLock<Option<SmallChunkTable>>>,
    /// Per chunk, its [`WideBvh`] once built; only when `wide`.
    wides: Vec<std::sync::OnceLock<Option<WideBvh>>>,
    wide: bool,
}

impl CheckedChunks {
    /// For a scene of `chunks` chunks; `one_geometry_chunk` when a single one of them is
    /// geometry (its views then search a [`WideBvh`]: see [`crate::wide`]).
    pub fn new(chunks: usize, one_geometry_chunk: bool) -> CheckedChunks {
        CheckedChunks {
            checked: (0..chunks)
                .map(|_| std::sync::atomic::AtomicBool::new(false))
                .collect(),
            tables: (0..chunks).map(|_| std::sync::OnceLock::new()).collect(),
            wides: (0..chunks).map(|_| std::sync::OnceLock::new()).collect(),
            wide: one_geometry_chunk,
        }
    }

    /// The view of chunk `id`'s payload, fully checked the first time; a small chunk's view
    /// searches its [`SmallChunkTable`], and in a scene of one geometry chunk a larger one's
    /// searches its [`WideBvh`], each built on first use.
    pub fn view<'a>(&'a self, id: u32, payload: &'a [u8]) -> Result<GeometryChunk<'a>, String> {
        use std::sync::atomic::Ordering::{Acquire, Release};
        let flag = self
            .checked
            .get(id as usize)
            .ok_or_else(|| format!("chunk {id} is out of range"))?;
        let chunk = if flag.load(Acquire) {
            GeometryChunk::parse_lazy(payload)?
        } else {
            let chunk = GeometryChunk::parse(payload).map_err(|e| format!("chunk {id}: {e}"))?;
            flag.store(true, Release);
            chunk
        };
        let table = self.tables[id as usize].get_or_init(|| SmallChunkTable::of(&chunk));
        let wide = match (self.wide, table) {
            (true, None) => self.wides[id as usize].get_or_init(|| WideBvh::of(&chunk)),
            _ => &None,
        };
        Ok(chunk.with_table(table.as_ref()).with_wide(wide.as_ref()))
    }
}

impl SmallChunkTable {
    /// The table of `chunk`'s triangles, or `None` when it has more than
    /// [`SMALL_CHUNK_TRIANGLES`] (or none).
    pub fn of(chunk: &GeometryChunk<'_>) -> Option<SmallChunkTable> {
        if chunk.tris.is_empty() || chunk.tris.len() > SMALL_CHUNK_TRIANGLES {
            return None;
        }
        let corners: Vec<Corners> = chunk.tris.iter().map(|t| chunk.corners(t)).collect();
        Some(SmallChunkTable::build(&corners))
    }
}

impl WideBvh {
    /// The wide BVH of `chunk`'s binary one, or `None` for a chunk whose root is a leaf.
    pub fn of(chunk: &GeometryChunk<'_>) -> Option<WideBvh> {
        let corners = chunk.tris.iter().map(|t| chunk.corners(t)).collect();
        WideBvh::build(chunk.nodes, chunk.frame(), corners)
    }
}
