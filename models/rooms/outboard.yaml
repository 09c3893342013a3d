# A second room, of our own design, to show that nothing is tied to room2: the bathroom sits on
# the outboard wall (top left), the bed's head is against the right wall, and the main door is in
# the bottom wall. Furniture is given as oriented boxes (centre, size, yaw) rather than polygons.
name: outboard
description: Single-patient room with the bathroom on the outboard wall.
areas:
  - name: main_room
    floor_type: tile
    polygon: [[0.0, 0.0], [4.0, 0.0], [4.0, 5.4], [0.0, 5.4], [0.0, 0.0]]
  - name: bathroom
    floor_type: rubber
    polygon: [[0.0, 3.8], [1.9, 3.8], [1.9, 5.4], [0.0, 5.4], [0.0, 3.8]]
furniture:
  - {name: bed, kind: bed, height: 0.6, support: 1.2, box: {center: [3.0, 2.3], size: [2.0, 0.95], yaw: 1.5707963267948966}}
  - {name: overbed_table, kind: table, height: 0.8, support: 0.9, box: {center: [1.9, 1.6], size: [0.8, 0.4], yaw: 1.5707963267948966}}
  - {name: patient_chair, kind: chair, height: 0.9, support: 1.1, box: {center: [1.6, 2.9], size: [0.6, 0.55], yaw: 0.3}}
  - {name: visitor_chair, kind: chair, height: 0.9, support: 1.05, box: {center: [0.5, 1.0], size: [0.5, 0.5]}}
  - {name: cabinet, kind: cabinet, height: 1.2, support: 1.1, box: {center: [3.7, 4.5], size: [0.4, 0.7]}}
  - {name: iv_stand, kind: iv_stand, height: 1.8, support: 0.6, box: {center: [3.75, 3.75], size: [0.3, 0.3]}}
  - {name: toilet, kind: toilet, height: 0.45, support: 0.7, box: {center: [0.3, 4.75], size: [0.55, 0.4]}}
  - {name: grab_bar, kind: grab_bar, height: 0.9, support: 1.3, box: {center: [0.35, 5.33], size: [0.55, 0.06]}}
  - {name: bath_sink, kind: sink, height: 0.9, support: 1.1, box: {center: [1.55, 5.15], size: [0.5, 0.4]}}
walls:
  - {start: [-0.025, -0.05], end: [-0.025, 5.45], thickness: 0.05}
  - {start: [4.025, -0.05], end: [4.025, 5.45], thickness: 0.05}
  - {start: [-0.05, 5.425], end: [4.05, 5.425], thickness: 0.05}
  - {start: [-0.05, -0.025], end: [2.9, -0.025], thickness: 0.05}   # the main door is 2.9..3.8
  - {start: [3.8, -0.025], end: [4.05, -0.025], thickness: 0.05}
  - {start: [0.0, 3.8], end: [1.0, 3.8], thickness: 0.05}           # the bathroom door is 1.0..1.9
  - {start: [1.9, 3.775], end: [1.9, 5.4], thickness: 0.05}
doors:
  - {name: bathroom_door, support: 0.85, polygon: [[1.0, 3.55], [1.9, 3.55], [1.9, 4.05], [1.0, 4.05], [1.0, 3.55]]}
  - {name: main_door, support: 0.9, polygon: [[2.9, -0.1], [3.8, -0.1], [3.8, 0.35], [2.9, 0.35], [2.9, -0.1]]}
lights:
  - {position: [2.0, 2.5], intensity: 5000.0}
  - {position: [0.9, 4.6], intensity: 3000.0}
places:
  - name: Bed_L
    furniture: bed
    start: {pose: [2.3, 2.4, 3.1416], sitting_point: [2.7, 2.4]}
    goal: {pose: [2.3, 2.4, 0.0], sitting_point: [2.7, 2.4]}
  - name: Bed_R
    furniture: bed
    start: {pose: [3.72, 2.4, 0.0], sitting_point: [3.3, 2.4]}
    goal: {pose: [3.72, 2.4, 3.1416], sitting_point: [3.3, 2.4]}
  - name: Toilet
    furniture: toilet
    start: {pose: [0.75, 4.75, 0.0], sitting_point: [0.3, 4.75]}
    goal: {pose: [0.75, 4.75, 0.0], sitting_point: [0.3, 4.75]}
  - name: Chair-Visitor
    furniture: visitor_chair
    start: {pose: [0.5, 1.45, 1.5708], sitting_point: [0.5, 1.0]}
    goal: {pose: [0.5, 1.45, 1.5708], sitting_point: [0.5, 1.0]}
  - name: Main Door
    start: {pose: [3.35, 0.25, 1.5708]}
    goal: {pose: [3.35, 0.25, -1.5708]}
  - name: Sink-Bath
    start: {pose: [1.55, 4.65, 1.5708]}
    goal: {pose: [1.55, 4.65, 1.5708]}
goal_sets:
  Bed_R: {Toilet: 0.4, Main Door: 0.6}
  Bed_L: {Toilet: 0.6, Chair-Visitor: 0.2, Main Door: 0.2}
  Toilet: {Bed_L: 0.5, Bed_R: 0.3, Sink-Bath: 0.2}
  Chair-Visitor: {Bed_L: 0.6, Toilet: 0.4}
  Main Door: {Bed_R: 0.7, Toilet: 0.3}
  Sink-Bath: {Bed_L: 0.7, Main Door: 0.3}
robot_starts:   # robot bases; the walker is in the grip, 0.49 m ahead (fallplan room check tests both footprints)
  - {name: main_door, robot: [3.55, 0.6, 3.1416]}      # inside the main door, facing the room's left
  - {name: visitor_corner, robot: [0.8, 3.0, 1.5708]}
