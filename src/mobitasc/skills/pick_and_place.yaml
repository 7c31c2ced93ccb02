# The paper's pick and place on a moving base (Fig. 5), with the pick, transport, approach,
# retract and return that the implementation needs. Each number is the paper's state in logs and
# figures (0 is the safe hold). Forces are the plate's F/T reading (plate frame, N): pressing down
# reads negative z. Every ${strategy.*} setting can be tuned with `mobitasc run --set strategy.NAME=V`.
skill: pick_and_place
description: >
  Cans of unknown size from a fixed stand into the corner of a plate on the driving base: each
  guarded in z, then in -y (the wall or the previous can), then in -x, under force control in z.
items: ${knowledge.pick_places}  # the cans' places on the stand (arm base frame), in order

parameters:
  height_max: ${knowledge.can_height_range[1]}
  # State 2 ends above the plate beyond the wall at x = 0 and beyond the previous can (or the wall
  # y = 0), reached straight down from the hover height, the can's bottom search_clearance above
  # the plate: the guarded z search is short.
  clear: ${knowledge.radius_max + strategy.approach_margin}
  search_y: ${clear if item.index == 0 else previous.placed[1] + knowledge.radius_max + clear}
  search_z: ${item.reach + strategy.search_clearance}
  # The TCP height in f1 at which the held can's bottom clears the tallest can on the plate.
  hover_height: ${2 * height_max + strategy.approach_clearance}
  above_stand: ${item.place[2] + height_max + strategy.approach_clearance}

hold:  # how a state holds an output where it is
  position: {impedance: {M: "${strategy.impedance_mass}", D: "${strategy.impedance_damping}", K: "${strategy.impedance_stiffness}"}}
  angle: {pi: {kp: "${strategy.rotation_kp}", ki: "${strategy.rotation_ki}"}}

tasks:
  pick:  # the TCP relative to the arm's base: the stand does not move
    f1: yumi_body
    f2: tcp_l
    o2: link_7_l
    controlled: arm
    objectives:
      # Without a pull towards the arm's first posture the far cans drive the elbow into its
      # limit, and the transport gets stuck there.
      - preferred_posture: {posture: "${start_q}", gain: "${strategy.posture_gain}"}
  place:  # the paper's chain: o1 the plate, f1 its inner corner, the base pose as chi_u
    o1: plate
    f1: plate_corner
    o2: link_7_l
    f2: tcp_l
    controlled: arm
    uncertain: base
    objectives:
      - plane_clearance: {point_frame: elbow_l, plane_frame: plate, point: [0.0, 0.0, "${strategy.elbow_clearance}"], normal: [0, 0, 1], min_distance: 0.0, gain: 2.0}
      - preferred_posture: {posture: "${strategy.posture}", gain: "${strategy.posture_gain}"}
      - manipulability: {frame: tcp_l, gain: "${strategy.manipulability_gain}", when: "${strategy.manipulability_gain > 0}"}

initial: pick_approach

safe_hold:  # stop searching and rise a little with the task that was running; the can stays held
  constraints: {all: hold}
  move: {to: {z: "${entry.z + strategy.retract_height}"}, time: 1.0}

states:
  return:  # state 1, from the second can on: the robot's own position control to above the next can
    number: 1
    joint_move:
      task: pick
      start: ${recorded.stand_posture}
      goals:
        - ["${item.place[0]}", "${item.place[1]}", "${above_stand}", "${start.phi}", 0.0, "${pi}"]
      time: ${strategy.transport_time}
      settle: ${strategy.ik_settle_time}
    transitions:
      - {when: reached, to: pick_descend}

  pick_approach:  # state 1, the first can: above its known place, the cup clear of the tallest can
    number: 1
    task: pick
    constraints: {all: hold}
    move:
      to: ["${item.place[0]}", "${item.place[1]}", "${above_stand}", "${entry.phi}", 0.0, "${pi}"]
      time: ${strategy.transport_time}
    transitions:
      - {when: reached, to: pick_descend}

  pick_descend:  # guarded, until the vacuum holds: the can's height is unknown
    number: 1
    task: pick
    on_entry: [{vacuum: on}]
    constraints:
      all: hold
      z: {velocity: "${-strategy.pick_speed}"}
    transitions:
      # Where it takes hold tells how far the can reaches below the cup: where the z search starts.
      - when: holding
        do: [{record: {reach: "${y.z - item.place[2]}"}}]
        to: pick_lift
      - when: {moved: {output: z, beyond: "${height_max - knowledge.can_height_range[0] + 0.05}"}}
        fail: "no can to pick within ${abs(y.z - entry.z):.3f} m of descent"

  pick_lift:  # high enough that the held can clears the cans still standing
    number: 1
    task: pick
    constraints: {all: hold}
    move:
      to: {z: "${item.place[2] + 2 * height_max + strategy.lift_height}"}
      time: ${strategy.lift_time}
    transitions:
      - {when: {all: [move_done, {holding: false}]}, fail: the can was lost while lifting}
      - {when: {all: [move_done, {base_known: false}]}, fail: "no base estimate: no camera frame has arrived"}
      - when: move_done
        do: [{record_once: {stand_posture: "${q}"}}]
        to: transport

  transport:  # state 2: joint space to above the search start, solved on the model for the base now
    number: 2
    holding: true
    joint_move:
      task: place
      start: ${strategy.posture}
      # First the joints that hold the can's bottom approach_clearance above the plate, then from
      # them the hover: the approach's descent stays in one family of solutions, away from the
      # limits near the plate.
      goals:
        - ["${clear}", "${search_y}", "${search_z + (strategy.approach_clearance - strategy.search_clearance)}", 0.0, 0.0, "${pi}"]
        - ["${clear}", "${search_y}", "${hover_height}", 0.0, 0.0, "${pi}"]
      time: ${strategy.transport_time}
      # Each solution settles on the model, its null space climbing the manipulability; the hover
      # is solved pulled towards the first one, and placing pulls towards it too, not the generic
      # posture: the descent and the searches stay in one well-conditioned solution. Stopping at the
      # first joints that reach a goal left some near a singular posture, and a hover far from it
      # made the descent swing through one, into the wall (docs/results.md).
      settle: ${strategy.ik_settle_time}
      posture_goal: 0
    transitions:
      - {when: reached, to: approach}

  approach:  # state 2 in f1, following the base: level at the hover height, then down
    number: 2
    task: place
    holding: true
    needs_base: true
    constraints: {all: hold}
    move:
      - {to: ["${clear}", "${search_y}", "${hover_height}", 0.0, 0.0, "${pi}"], speed: "${strategy.approach_speed}", min_time: 0.25}
      - {to: ["${clear}", "${search_y}", "${search_z}", 0.0, 0.0, "${pi}"], speed: "${strategy.approach_speed}", min_time: 0.25}
    transitions:
      - {when: reached, to: contact_z}

  contact_z:  # state 3: move to contact in z
    number: 3
    task: place
    holding: true
    needs_base: true
    contact: true
    on_entry: [tare]
    constraints:
      all: hold
      z: {velocity: "${-strategy.search_speed_z}"}
    transitions:
      - {when: {force: {axis: z, below: "${strategy.contact_force_z}"}}, to: contact_y}
      - when: {moved: {output: z, beyond: "${strategy.search_distance_z}"}}
        fail: "no z contact within ${strategy.search_distance_z} m"

  contact_y:  # state 4: z by force, search in -y (the wall or the previous can)
    number: 4
    task: place
    holding: true
    needs_base: true
    contact: true
    constraints:
      z: {force: "${-strategy.force_reference_z}", M: "${strategy.impedance_mass}", D: "${strategy.force_damping}"}
      y: {velocity: "${-strategy.search_speed_xy}"}
    transitions:
      # The sliding level (friction with the plate and a neighbour) is F_y over the first
      # sliding_window seconds of the search.
      - {when: {force: {axis: y, changes_by: "${strategy.contact_force_xy}", window: "${strategy.sliding_window}"}}, to: contact_x}
      - when: {moved: {output: y, beyond: "${strategy.search_distance_xy}"}}
        fail: "no y contact within ${strategy.search_distance_xy} m"

  contact_x:  # state 5: search in -x; y held by force against the neighbour (the paper: impedance)
    number: 5
    task: place
    holding: true
    needs_base: true
    contact: true
    constraints:
      y: {force: "${strategy.hold_force_xy}", M: "${strategy.impedance_mass}", D: "${strategy.force_damping}"}
      x: {velocity: "${-strategy.search_speed_xy}"}
    transitions:
      - {when: {force: {axis: x, changes_by: "${strategy.contact_force_xy}", window: "${strategy.sliding_window}"}}, to: release}
      - when: {moved: {output: x, beyond: "${strategy.search_distance_xy}"}}
        fail: "no x contact within ${strategy.search_distance_xy} m"

  release:  # state 6
    number: 6
    task: place
    needs_base: true
    contact: true
    on_entry:
      - {record: {placed: "${entry.position}"}}
      - {vacuum: off}
    constraints: {x: hold}
    transitions:
      - {when: {all: [{holding: false}, {after: 0.2}]}, to: retract}

  retract:  # up to where the transport came down from: the return starts above every can
    number: 6
    task: place
    needs_base: true
    constraints: {all: hold}
    move:
      to: {z: "${max(entry.z + strategy.retract_height, hover_height)}"}
      time: ${strategy.lift_time}
    transitions:
      - {when: {all: [move_done, items_left]}, do: [next_item], to: return}
      - {when: move_done, to: done}

  done:
    number: 6
    task: place
    final: true
    constraints: {all: hold}

expect:  # what the metrics judge on the simulator's truth
  placed: {x: wall, y: neighbour}  # in the corner, each can against the one before
  force: {axis: z, reference: "${strategy.force_reference_z}", states: [contact_y, contact_x], contact_states: [contact_z, contact_y, contact_x]}
