//! Paints regions, the selection's handles and the shape being drawn. Fills are
//! triangulated (cached per region until its points change) so concave T and L
//! shaped markings fill correctly.

use super::editor::{Editor, Tool};
use super::view::View;
use crate::classes::{ClassTable, NUM_CLASSES};
use crate::formats::label_file::{LabelFile, Point, Region};
use crate::geometry::lane_band::lane_band;
use crate::geometry::polygon::triangulate;
use egui::{Color32, Mesh, Painter, Pos2, Rect, Shape, Stroke, pos2};
use std::collections::HashMap;

/// Handle radius in screen points; also the grab distance for vertices.
pub const HANDLE_RADIUS: f32 = 5.0;

#[derive(Debug, Clone)]
pub struct OverlayStyle {
    pub fill_opacity: f32,
    pub outline_only: bool,
    pub hidden_classes: [bool; NUM_CLASSES],
}

impl OverlayStyle {
    pub fn shows(&self, region: &Region, classes: &ClassTable) -> bool {
        !region.hidden && classes.index_of(&region.class).is_some_and(|c| !self.hidden_classes[c as usize])
    }
}

pub fn class_color(classes: &ClassTable, index: u8) -> Color32 {
    let [r, g, b] = classes.color(index).unwrap_or([200, 200, 200]);
    Color32::from_rgb(r, g, b)
}

#[derive(Default)]
pub struct RegionPainter {
    /// Region id -> the points it was triangulated for and the triangles.
    triangles: HashMap<u64, (Vec<Point>, Vec<[u32; 3]>)>,
}

impl RegionPainter {
    /// Drops cached triangulations (another image's regions share ids).
    pub fn clear(&mut self) {
        self.triangles.clear();
    }

    fn triangles_of(&mut self, region: &Region) -> &[[u32; 3]] {
        let entry = self.triangles.entry(region.id).or_default();
        if entry.0 != region.points {
            *entry = (region.points.clone(), triangulate(&region.points));
        }
        &entry.1
    }

    pub fn paint_regions(&mut self, painter: &Painter, view: &View, labels: &LabelFile, classes: &ClassTable, style: &OverlayStyle) {
        let visible = view.visible_image_rect();
        let alpha = (style.fill_opacity.clamp(0.0, 1.0) * 255.0) as u8;
        let mut screen: Vec<Pos2> = Vec::new();
        for region in labels.regions.iter().filter(|r| style.shows(r, classes)) {
            if !bounds(&region.points).intersects(visible) {
                continue;
            }
            let color = class_color(classes, classes.index_of(&region.class).unwrap_or(0));
            screen.clear();
            screen.extend(region.points.iter().map(|&p| view.to_screen(p)));
            if !style.outline_only && alpha > 0 {
                let fill = Color32::from_rgba_unmultiplied(color.r(), color.g(), color.b(), alpha);
                let mut mesh = Mesh::default();
                for &pos in &screen {
                    mesh.colored_vertex(pos, fill);
                }
                for t in self.triangles_of(region) {
                    mesh.add_triangle(t[0], t[1], t[2]);
                }
                painter.add(Shape::mesh(mesh));
            }
            let stroke = Stroke::new(if region.locked { 1.0 } else { 1.5 }, color);
            if region.source.is_some() {
                // Machine-made regions are dashed until a labeler edits or accepts them.
                screen.push(screen[0]);
                painter.extend(Shape::dashed_line(&screen, Stroke::new(2.0, color), 6.0, 4.0));
            } else {
                painter.add(Shape::closed_line(screen.clone(), stroke));
            }
        }
    }

    /// Vertex handles and edge-midpoint handles of the selected region.
    pub fn paint_selection(&self, painter: &Painter, view: &View, region: &Region, selected_vertex: Option<usize>) {
        let screen: Vec<Pos2> = region.points.iter().map(|&p| view.to_screen(p)).collect();
        painter.add(Shape::closed_line(screen.clone(), Stroke::new(2.5, Color32::WHITE)));
        if region.locked {
            return;
        }
        for (a, b) in edges(&screen) {
            painter.circle_stroke(a + (b - a) / 2.0, HANDLE_RADIUS - 1.5, Stroke::new(1.5, Color32::WHITE));
        }
        for (i, &p) in screen.iter().enumerate() {
            let fill = if selected_vertex == Some(i) { Color32::YELLOW } else { Color32::WHITE };
            painter.rect_filled(Rect::from_center_size(p, egui::Vec2::splat(HANDLE_RADIUS * 1.6)), 1.0, fill);
            painter.rect_stroke(
                Rect::from_center_size(p, egui::Vec2::splat(HANDLE_RADIUS * 1.6)),
                1.0,
                Stroke::new(1.0, Color32::BLACK),
                egui::StrokeKind::Outside,
            );
        }
    }

    /// The polygon or lane band being drawn, with a rubber band to the cursor.
    pub fn paint_draft(&self, painter: &Painter, view: &View, editor: &Editor, cursor: Option<Point>, color: Color32) {
        if editor.draft.is_empty() {
            return;
        }
        let mut points = editor.draft.clone();
        points.extend(cursor);
        let screen: Vec<Pos2> = points.iter().map(|&p| view.to_screen(p)).collect();
        let stroke = Stroke::new(2.0, color);
        if editor.tool == Tool::LaneBand {
            if let Some(band) = lane_band(&points, editor.band_width()) {
                let outline = band.iter().map(|&p| view.to_screen(p)).collect();
                painter.add(Shape::closed_line(outline, stroke));
            }
            painter.add(Shape::dashed_line(&screen, Stroke::new(1.0, Color32::WHITE), 6.0, 4.0));
        } else {
            painter.add(Shape::line(screen.clone(), stroke));
            painter.circle_stroke(screen[0], HANDLE_RADIUS + 2.0, Stroke::new(2.0, Color32::WHITE));
        }
        for &p in &screen[..editor.draft.len()] {
            painter.circle_filled(p, 3.0, Color32::WHITE);
        }
    }
}

/// Consecutive vertex pairs of a closed polygon.
pub fn edges(points: &[Pos2]) -> impl Iterator<Item = (Pos2, Pos2)> + '_ {
    (0..points.len()).map(move |i| (points[i], points[(i + 1) % points.len()]))
}

fn bounds(points: &[Point]) -> Rect {
    points.iter().fold(Rect::NOTHING, |r, p| r.union(Rect::from_pos(pos2(p[0] as f32, p[1] as f32))))
}
