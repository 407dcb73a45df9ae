# Knowledge graph of the WAY-EEG-GAL grasp-and-lift task: the copilot's state machine follows it.
#
# states       the five motion states (ids as in bci_interfaces/CopilotVerdict) and what each is.
# evidence     named facts read from the external sensors (/sensors/grasp: grip_force_n, load_force_n,
#              object_height_m) or from the task's events (/trial/events). A sensor fact holds once its
#              test has been true for min_duration_s (debounce); an event fact holds from its event on
#              (latched) until the event named in `until`, or for one step (`pulse`).
# transitions  the allowed moves: from -> to when all of `all_of` hold and at least one of `any_of`
#              (when given). Any move not listed is impossible: it is refused and counted.
# reset        the event that starts a new lift: the machine returns to `to` from any state (counted as
#              a reset, not as a refused transition).
# label_model  how the machine follows the label model alone when sensors are off or silent.
#
# Levels are physiological, fixed from the dataset's figures (WAY-EEG-GAL.md), never tuned to a score.
name: way_eeg_gal_grasp_and_lift
version: 1
initial_state: RETURNING

states:
  - name: SEARCHING
    id: 0
    description: cued, then reaching for the object (LED on to first digit touch)
  - name: LIFTING
    id: 1
    description: grasping and loading the object (first digit touch to lift-off)
  - name: HOLDING
    id: 2
    description: object lifted and held in the air (lift-off to LED off)
  - name: PUTTING
    id: 3
    description: moving the object down, replacing and releasing it (LED off to both digits released)
  - name: RETURNING
    id: 4
    description: hand moving back to rest, then at rest until the next cue (released to the next LED on)

sensors:
  grip_force_n: {unit: N, description: grip force GF, mean normal force of the two contact plates}
  load_force_n: {unit: N, description: load force LF, summed tangential force of the two plates}
  object_height_m: {unit: m, description: height of the object's position sensor (Pz1)}

events: [trial_start, led_on, led_off, trial_end]

evidence:
  grip_contact:
    description: grip force above contact level
    sensor: grip_force_n
    test: above
    level: 0.10            # N; the plates' noise floor is a few hundredths of a newton
    min_duration_s: 0.010
  load_rising:
    description: load force rising
    sensor: load_force_n
    test: slope_above
    level: 5.0             # N/s; peak dLF/dt is about 17 N/s in the load phase
    slope_window_s: 0.020
    min_duration_s: 0.020
  object_above_table:
    description: object height above the table
    sensor: object_height_m
    test: above_table
    level: 0.002           # m above the table; the table is the object's height at rest (learned causally)
    min_duration_s: 0.010
  led_off:
    description: LED cue off (the cue to replace the object)
    event: led_off
    until: trial_start
  release:
    description: release (grip force dropped below release level)
    sensor: grip_force_n
    test: below
    level: 0.05            # N; below the contact level (hysteresis), so a light hold is not a release
    min_duration_s: 0.020
  led_on:
    description: LED cue on (the cue to reach)
    event: led_on
    pulse: true

transitions:
  - {from: SEARCHING, to: LIFTING, any_of: [grip_contact, load_rising]}
  - {from: LIFTING, to: HOLDING, all_of: [grip_contact, object_above_table]}
  - {from: HOLDING, to: PUTTING, all_of: [led_off]}
  - {from: PUTTING, to: RETURNING, all_of: [release]}
  - {from: RETURNING, to: SEARCHING, all_of: [led_on]}

reset:
  # a lift's window begins with the hand at rest
  event: trial_start
  to: RETURNING

table:
  # the table's height is the object's height while the hand is off it (no grip contact) in these
  # states, averaged with this time constant
  learn_in: [RETURNING, SEARCHING]
  time_constant_s: 0.5

label_model:
  # the classifier's most probable state must differ from the machine's for this many consecutive
  # decoded points, each with at least this probability, before the machine moves there
  min_consecutive_points: 3
  min_probability: 0.5
  # the machine may move along at most this many allowed transitions at once (1 = only direct moves;
  # 2 = it may pass through one state the classifier did not report, e.g. a short LIFTING)
  # a trial_start still resets the machine to RETURNING: it marks a lift's window, not a sensor
  max_transitions_per_move: 2
