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
# mean_duration_s of each state: its mean duration in WAY-EEG-GAL (P1's event times, docs/way-eeg-gal.md;
# RETURNING: from release to the window's end, plus the 2 s before the next lift's LED cue).
#
# Levels are physiological, fixed from the dataset's figures (docs/way-eeg-gal.md), never tuned to a score.
name: way_eeg_gal_grasp_and_lift
version: 1
initial_state: RETURNING

states:
  - name: SEARCHING
    id: 0
    description: cued, then reaching for the object (LED on to first digit touch)
    mean_duration_s: 1.07
  - name: LIFTING
    id: 1
    description: grasping and loading the object (first digit touch to lift-off)
    mean_duration_s: 0.28
  - name: HOLDING
    id: 2
    description: object lifted and held in the air (lift-off to LED off)
    mean_duration_s: 2.26
  - name: PUTTING
    id: 3
    description: moving the object down, replacing and releasing it (LED off to both digits released)
    mean_duration_s: 0.99
  - name: RETURNING
    id: 4
    description: hand moving back to rest, then at rest until the next cue (released to the next LED on)
    mean_duration_s: 5.2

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
  # with no (live) sensors the machine filters the label model's state probabilities through this
  # graph as a hidden Markov model (forward filter, causal): between two decoded points dt apart a
  # state is left with probability 1 - exp(-dt / mean_duration_s), only along the allowed moves; the
  # classifier's probabilities weigh the states; the machine's state is the most probable one. A
  # state the classifier reports with at least min_probability while the graph gives it less than
  # unreachable_below of the prior is an impossible move: refused and counted (once per run).
  # A trial_start still resets the machine to RETURNING: it marks a lift's window, not a sensor.
  # evidence_exponent < 1 would temper the classifier's probabilities (successive windows overlap);
  # 1 followed the labelled states best on the stand-in's validation lifts.
  min_probability: 0.5
  unreachable_below: 0.001
  evidence_exponent: 1.0
