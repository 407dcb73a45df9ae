# An event of the grasp-and-lift task: a lift starts or ends, the LED cue goes on or off.

uint8 TRIAL_START = 0                       # the lift's window begins
uint8 LED_ON = 1                            # the cue to reach, grasp and lift
uint8 LED_OFF = 2                           # the cue to replace the object and release
uint8 TRIAL_END = 3                         # the lift's window ends

std_msgs/Header header                      # stamp: time of the event (replay or acquisition clock)
uint8 event                                 # one of the constants above
string event_name                           # "trial_start", "led_on", "led_off" or "trial_end"
uint64 sample_index                         # index of the event at the EEG rate (500 Hz) since the stream began
uint16 participant                          # 1..12
uint16 series                               # 1..9
uint16 lift                                 # 1-based lift number within the series
uint8 weight_id                             # dataset's weight id: 1 = 165 g, 2 = 330 g, 4 = 660 g
float32 weight_kg                           # kg, the object's mass for this lift
uint8 surface_id                            # dataset's surface id: 1, 2 or 3
builtin_interfaces/Time source_wall_time    # wall-clock time at which the source published the event
