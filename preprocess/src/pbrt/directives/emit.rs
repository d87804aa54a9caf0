//! Shapes handed to preprocessing: each pbrt shape as a mesh, in world space, with the
//! outcore material of its pbrt material and area light, wound so that an emitter emits
//! where pbrt's would; inside `ObjectBegin`, kept as a prototype instead.

use super::*;

impl<E: FnMut(InputTri) -> Result<(), PreprocessError>> Run<'_, E> {
    pub(super) fn shape(
        &mut self,
        ty: &str,
        p: &Params,
        path: &Path,
        at: At,
    ) -> Result<(), Failure> {
        let material = self.state.material;
        self.affected(&self.material_notes[material].clone())?;
        if self.state.area.is_some() && self.defining.is_none() {
            self.affected(&self.state.area_notes.clone())?;
        }
        if self.pbrt_materials[material].1.invisible {
            return Ok(());
        }
        let mesh = match ty {
            "trianglemesh" => shapes::triangle_mesh(p, ty)?,
            "loopsubdiv" => {
                let levels = p.int("levels", 3)?;
                let levels = u32::try_from(levels)
                    .map_err(|_| Failure::Here(format!("loopsubdiv: levels {levels} < 0")))?;
                subdivision::loop_subdivide(&shapes::triangle_mesh(p, ty)?, levels)?
            }
            "bilinearmesh" => shapes::bilinear_mesh(p)?,
            "plymesh" => {
                let file = p
                    .string("filename")?
                    .ok_or_else(|| Failure::Here("plymesh without a filename".into()))?;
                if p.string("displacement")?.is_some() {
                    self.warn(
                        "Shape \"plymesh\": no displacement yet: ignored".into(),
                        path,
                        at,
                    )?;
                }
                shapes::ply_mesh(&self.root.join(file)).map_err(Failure::Nested)?
            }
            "sphere" => shapes::sphere(p)?,
            "disk" => shapes::disk(p)?,
            "cylinder" => shapes::cylinder(p)?,
            "curve" => {
                return Err(Failure::Warning("no curves yet: left out".into()));
            }
            other => return Err(Failure::Here(format!("unknown shape {other:?}"))),
        };
        if p.nums("alpha")?.is_some() || p.string("alpha")?.is_some() {
            self.warn(
                format!("Shape {ty:?}: no alpha cut-outs yet: opaque"),
                path,
                at,
            )?;
        }
        p.nums("S")?;
        p.nums("faceIndices")?;
        // Quadrics' normals are their own; a mesh's shading normals choose its emitting side.
        let normals_orient = !matches!(ty, "sphere" | "disk" | "cylinder");
        let area = self.state.area;
        if self.defining.is_some() {
            let ours = self.our_material(material, [0.0; 3]);
            let ctm = self.state.ctm;
            let def = self.defining.as_mut().expect("checked");
            def.1.push(Instanced {
                mesh: Arc::new(mesh),
                ctm,
                material: ours,
            });
            if area.is_some() {
                self.warn(
                    "Shape: area lights in object instances do not emit (as in pbrt-v4)".into(),
                    path,
                    at,
                )?;
            }
            return Ok(());
        }
        let ours = self.our_material(material, area.unwrap_or([0.0; 3]));
        let (ctm, reverse) = (self.state.ctm, self.state.reverse);
        self.emit_mesh(&mesh, &ctm, reverse, ours, normals_orient)
            .map_err(Failure::Nested)
    }

    /// outcore's material for pbrt material `m` emitting `ke`.
    pub(super) fn our_material(&mut self, m: usize, ke: [f32; 3]) -> u32 {
        let key = (m, ke.map(f32::to_bits));
        if let Some(&i) = self.material_of.get(&key) {
            return i;
        }
        let (name, mapped) = &self.pbrt_materials[m];
        let index = self.materials.len() as u32;
        self.materials.push(Material {
            name: name.clone(),
            kd: mapped.kd,
            ks: mapped.ks,
            nu: mapped.nu,
            nv: mapped.nv,
            ke,
            texture: None,
            light_pdf_area: 0.0,
            surface: mapped.surface,
        });
        self.material_textures.push(mapped.texture.clone());
        self.material_of.insert(key, index);
        index
    }

    /// Hands out `mesh`'s triangles in world space. Where `orient`, an emitting mesh's
    /// triangles are wound so that they emit where pbrt's would: on the side of the
    /// shading normals where the mesh has them, else of the geometric normal, turned over by
    /// `ReverseOrientation` and by a transform that swaps handedness.
    pub(super) fn emit_mesh(
        &mut self,
        mesh: &Mesh,
        ctm: &DMat4,
        reverse: bool,
        material: u32,
        orient: bool,
    ) -> Result<(), PreprocessError> {
        let m = ctm.as_mat4();
        let linear = Mat3::from_mat4(m);
        let normal_matrix = linear.inverse().transpose();
        let swaps = linear.determinant() < 0.0;
        let emissive = self.materials[material as usize]
            .ke
            .iter()
            .any(|&c| c > 0.0);
        for t in &mesh.tris {
            let [a, b, c] = t.map(|i| i as usize);
            let mut p = [a, b, c].map(|i| m.transform_point3(mesh.p[i]));
            if self.dropped.drops(&p) {
                continue;
            }
            let cross = (p[1] - p[0]).cross(p[2] - p[0]);
            let mut n = mesh
                .n
                .as_ref()
                .map(|n| [a, b, c].map(|i| (normal_matrix * n[i]).normalize_or_zero()));
            let mut uv = mesh.uv.as_ref().map(|uv| [a, b, c].map(|i| uv[i]));
            if emissive {
                let mut want = if swaps != reverse { -cross } else { cross };
                if let (Some(n), true) = (&n, orient) {
                    let shading: Vec3 = n.iter().copied().sum();
                    if want.dot(shading) < 0.0 {
                        want = -want;
                    }
                }
                if want.dot(cross) < 0.0 {
                    p.swap(1, 2);
                    if let Some(n) = &mut n {
                        n.swap(1, 2);
                    }
                    if let Some(uv) = &mut uv {
                        uv.swap(1, 2);
                    }
                }
            }
            (self.emit)(InputTri { p, n, uv, material })?;
            self.triangles += 1;
        }
        Ok(())
    }
}
