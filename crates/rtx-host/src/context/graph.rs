//! The node graph of a context: Group, GeometryGroup, Transform and Selector nodes, their
//! children, matrices and ray masks.

use super::*;

impl Context {
    fn add_node(&mut self, name: &str, kind: NodeKind) -> NodeHandle {
        self.nodes.push(Node {
            name: name.to_string(),
            kind,
            ray_mask: u32::MAX,
            vars: Vars::new(),
        });
        self.graph_changed = true;
        NodeHandle(self.nodes.len() as u32 - 1)
    }
    fn check_accel(&self, a: AccelHandle) -> Result<(), HostError> {
        if a.index() >= self.accels.len() {
            return err(format!("acceleration {} does not exist", a.0));
        }
        Ok(())
    }
    fn check_nodes(&self, c: &[NodeHandle]) -> Result<(), HostError> {
        if let Some(n) = c.iter().find(|n| n.index() >= self.nodes.len()) {
            return err(format!("node {} does not exist", n.0));
        }
        Ok(())
    }

    pub fn create_group(
        &mut self,
        name: &str,
        children: Vec<NodeHandle>,
        accel: AccelHandle,
    ) -> Result<NodeHandle, HostError> {
        self.check_accel(accel)?;
        self.check_nodes(&children)?;
        Ok(self.add_node(name, NodeKind::Group { children, accel }))
    }
    /// A GeometryGroup over `children` (geometry instances), with the acceleration structure
    /// `accel`, built by [`Context::build`] or the first launch. It is a node: the root of a
    /// `trace`, or a child of a Group, Transform or Selector.
    ///
    /// ```
    /// use rtx_host::{BuildQuality, Context, Ray, TriangleMesh};
    /// let mut ctx = Context::new(rtx_reader::parse_and_verify("").unwrap());
    /// let tri = TriangleMesh {
    ///     vertices: vec![[-1.0, -1.0, 2.0], [1.0, -1.0, 2.0], [0.0, 1.0, 2.0]],
    ///     indices: vec![[0, 1, 2]],
    ///     ..TriangleMesh::default()
    /// };
    /// let g = ctx.create_triangles("tri", tri).unwrap();
    /// let i = ctx.create_instance("tri", g, vec![]).unwrap();
    /// let accel = ctx.create_acceleration(BuildQuality::Sah);
    /// let root = ctx.create_geometry_group("scene", vec![i], accel).unwrap();
    /// ctx.build().unwrap();
    /// let ray = Ray {
    ///     origin: [0.0, 0.0, 0.0],
    ///     direction: [0.0, 0.0, 1.0],
    ///     tmin: 0.0,
    ///     tmax: f64::INFINITY,
    ///     ray_type: 0,
    ///     precision: rtx_ir::ScalarType::F32,
    /// };
    /// assert_eq!(ctx.query(root, &ray, false).unwrap().map(|h| h.t), Some(2.0));
    /// ```
    pub fn create_geometry_group(
        &mut self,
        name: &str,
        children: Vec<InstanceHandle>,
        accel: AccelHandle,
    ) -> Result<NodeHandle, HostError> {
        self.check_accel(accel)?;
        if let Some(i) = children.iter().find(|i| i.index() >= self.instances.len()) {
            return err(format!("geometry instance {} does not exist", i.0));
        }
        Ok(self.add_node(name, NodeKind::GeometryGroup { children, accel }))
    }
    pub fn create_transform(
        &mut self,
        name: &str,
        matrix: Matrix,
        child: Option<NodeHandle>,
    ) -> Result<NodeHandle, HostError> {
        self.check_nodes(child.as_slice())?;
        Ok(self.add_node(name, NodeKind::Transform { matrix, child }))
    }
    pub fn create_selector(
        &mut self,
        name: &str,
        children: Vec<NodeHandle>,
        visit: ProgId,
    ) -> Result<NodeHandle, HostError> {
        self.check_nodes(&children)?;
        self.program_of_kind(visit, ProgramKind::Visit, "a selector's visit program")?;
        Ok(self.add_node(name, NodeKind::Selector { children, visit }))
    }
    pub fn node(&self, n: NodeHandle) -> &Node {
        &self.nodes[n.index()]
    }
    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }
    /// Changes a Transform node's matrix; the structures above it are refitted.
    pub fn set_matrix(&mut self, n: NodeHandle, m: Matrix) -> Result<(), HostError> {
        match &mut self.nodes[n.index()].kind {
            NodeKind::Transform { matrix, .. } => *matrix = m,
            _ => {
                return err(format!(
                    "node `{}` is not a Transform",
                    self.nodes[n.index()].name
                ))
            }
        }
        self.graph_changed = true;
        Ok(())
    }
    /// Sets the children of a Group or Selector (structures are rebuilt).
    pub fn set_children(&mut self, n: NodeHandle, new: Vec<NodeHandle>) -> Result<(), HostError> {
        self.check_nodes(&new)?;
        let node = &mut self.nodes[n.index()];
        match &mut node.kind {
            NodeKind::Group { children, accel } => {
                *children = new;
                self.accels[accel.index()].state = AccelState::NeedsBuild;
            }
            NodeKind::Selector { children, .. } => *children = new,
            _ => return err(format!("node `{}` has no node children", node.name)),
        }
        self.graph_changed = true;
        Ok(())
    }
    pub fn set_node_ray_mask(&mut self, n: NodeHandle, mask: u32) {
        self.nodes[n.index()].ray_mask = mask;
    }
}
