# Intervention spaces and sampling distributions for the pushing tasks.
#
# A space maps intervention variables to [low, high] bounds. Each bound is a number (the same for every
# dimension) or a list: either the variable's full dimension or a shorter list that is repeated
# (joint_positions take three values per finger). A fixed value is written as a single number or list.
# A goal resting on the table is spelled the same everywhere: goal_position's z `null`, z left out ([r, theta]),
# or z equal to half the goal's height. A space whose z bound is `null` (A, B) keeps the goal resting; one with
# a z range (paper) also admits other heights.
# `isotropic: true` samples one value for all dimensions (a cube instead of a cuboid).
# `base: NAME` starts from another entry and overrides its variables.
#
# Angles in rad, lengths in m, masses in kg. Positions are cylindrical: (r, theta) about the arena centre;
# goal z is the centre's height above the table (the floor).

spaces:
  # CausalWorld's pushing spaces (space A trains, space B is held out). They do not vary the block's
  # friction (CausalWorld's pushing task has no space for it), so neither do these: it stays at its default
  # 1.0, and protocols P10/P11 ("all") leave it alone, as CausalWorld's do.
  A:
    joint_positions: [[-1.57, -1.2, -3.0], [-0.69, 0.0, 0.0]]
    block_size: [0.055, 0.075]
    goal_size: [0.055, 0.075]
    block_mass: [0.015, 0.045]
    floor_friction: [0.3, 0.6]
    block_position: [[0.0, -3.141592653589793], [0.11, 3.141592653589793]]
    block_yaw: [-3.141592653589793, 3.141592653589793]
    goal_position: [[0.0, -3.141592653589793, null], [0.11, 3.141592653589793, null]]
    goal_yaw: [-3.141592653589793, 3.141592653589793]
  B:
    joint_positions: [[-0.69, 0.0, 0.0], [1.0, 1.57, 3.0]]
    block_size: [0.075, 0.095]
    goal_size: [0.075, 0.095]
    block_mass: [0.045, 0.1]
    floor_friction: [0.6, 0.8]
    block_position: [[0.11, -3.141592653589793], [0.15, 3.141592653589793]]
    block_yaw: [-3.141592653589793, 3.141592653589793]
    goal_position: [[0.11, -3.141592653589793, null], [0.15, 3.141592653589793, null]]
    goal_yaw: [-3.141592653589793, 3.141592653589793]
  # A_B, CausalWorld's pushing default, is the per-dimension union of A and B (built in code).

  # Everything the paper's tasks and their out-of-distribution evaluations reach. The paper varies no
  # friction; block friction spans the floor's range of A and B up to its default 1.0.
  paper:
    joint_positions: [[-1.57, -1.2, -3.0], [1.0, 1.57, 3.0]]
    block_size: [0.015, 0.115]
    goal_size: [0.015, 0.115]
    block_mass: [0.015, 0.6]
    block_friction: [0.3, 1.0]
    floor_friction: [0.3, 0.8]
    block_position: [[0.0, -3.141592653589793], [0.15, 3.141592653589793]]
    block_yaw: [-3.141592653589793, 3.141592653589793]
    goal_position: [[0.0, -3.141592653589793, 0.0], [0.17, 3.141592653589793, 0.3]]
    goal_yaw: [-3.141592653589793, 3.141592653589793]

distributions:
  # CausalWorld's default pushing task: 0.065 m cube of 0.02 kg at (0, -0.08), goal at (0, +0.08).
  causalworld_default:
    block_size: 0.065
    block_mass: 0.02
    block_position: [0.08, -1.5707963267948966]
    block_yaw: 0.0
    goal_position: [0.08, 1.5707963267948966, null]
    goal_yaw: 0.0

  # The paper's preliminary task (Table 1, first column): every variable fixed. Its goal height 0.0375 m
  # is half of Table 1's 0.075 m block, so the paper's fixed block is taken to be a 0.075 m cube.
  paper_fixed:
    base: causalworld_default
    block_size: 0.075
    block_mass: 0.15
    goal_position: [0.08, 1.5707963267948966, 0.0375]

  # The preliminary task with the start pose jittered by up to 0.02 rad per joint (the evaluation's noise),
  # so that a policy learned on it must react to where the fingers are rather than replay one trajectory.
  paper_fixed_jitter:
    base: paper_fixed
    joint_positions: [[-0.02, 0.7653982, -0.8053982], [0.02, 0.8053982, -0.7653982]]

  # Task 1, random size (goal tied to the block). Table 1 gives [0.015, 0.095] for both the intermediate
  # and the advanced stage; the text says "sampled independently from 0.035 to 0.095". The intermediate
  # stage is read as cubes ("a fixed size or minor shape variations"), the advanced one as free cuboids.
  size_intermediate:
    base: paper_fixed
    block_size: {low: 0.015, high: 0.095, isotropic: true}
    goal_position: [0.08, 1.5707963267948966, null]
  size_advanced:
    base: size_intermediate
    block_size: [0.015, 0.095]
  size_advanced_text:
    base: size_intermediate
    block_size: [0.035, 0.095]
  # 67 % wider than the text's range, as the paper widened it for testing.
  size_ood:
    base: size_intermediate
    block_size: [0.015, 0.115]

  # Task 2, random goal.
  goal_intermediate:
    base: paper_fixed
    goal_position: [[0.04, 0.0, 0.0375], [0.12, 3.141592653589793, 0.0375]]
  goal_advanced:
    base: paper_fixed
    goal_position: [[0.0, -3.141592653589793, 0.0375], [0.15, 3.141592653589793, 0.0375]]
    goal_yaw: [-3.141592653589793, 3.141592653589793]
  # 13 % wider radius; goals with less than half their area in the arena box are resampled.
  goal_ood:
    base: goal_advanced
    goal_position: [[0.0, -3.141592653589793, 0.0375], [0.17, 3.141592653589793, 0.0375]]

  # Task 3, random mass (not observed by the agent).
  mass_intermediate:
    base: paper_fixed
    block_mass: [0.05, 0.25]
  mass_advanced:
    base: paper_fixed
    block_mass: [0.015, 0.5]
  # 21 % wider.
  mass_ood:
    base: paper_fixed
    block_mass: [0.015, 0.6]

# CausalWorld's pushing evaluation protocols, adapted to these variables: each draws the listed variables
# from space A or B once, right after reset, on top of the evaluated task's fixed configuration.
# `all` draws every variable of the space: start pose, block size (the goal's follows), mass, floor friction,
# block and goal poses; not the block's friction, which CausalWorld's pushing protocols leave at its default.
protocols:
  P0: {}
  P1: {block_mass: A}
  P2: {block_mass: B}
  P3: {block_size: A}
  P4: {block_position: A, block_yaw: A}
  P5: {goal_position: A, goal_yaw: A}
  P6: {block_position: B, block_yaw: B, goal_position: B, goal_yaw: B}
  P7: {block_position: A, block_yaw: A, goal_position: A, goal_yaw: A, block_mass: A}
  P8: {block_position: B, block_yaw: B, goal_position: B, goal_yaw: B, block_mass: B}
  P9: {block_position: B, block_yaw: B, goal_position: B, goal_yaw: B, block_mass: B, floor_friction: B}
  P10: {all: A}
  P11: {all: B}
