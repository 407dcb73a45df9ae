# A chunk of consecutive samples of one multichannel stream (EEG, EMG, kinematics, sensors).
# Modelled on ROS-Neuro's NeuroFrame, flattened into one row-major array.

std_msgs/Header header                      # stamp: time of the first sample of the chunk (replay or acquisition clock); frame_id: the stream's frame (e.g. way_eeg_gal for kinematics)
float64 sampling_rate                       # Hz, nominal rate of this stream
uint64 first_sample                         # index of the chunk's first sample, counted at this stream's rate since the stream began; a jump is a gap
uint32 n_samples                            # number of samples (rows) in data
string[] channel_names                      # one name per channel (column of data), in order
string unit                                 # unit of every value in data: "uV" (EEG), "uV" (EMG, as recorded), "m", "N"
float32[] data                              # n_samples x len(channel_names) values, row-major (sample after sample)
uint32[] flagged_samples                    # row indices (0-based, within this chunk) of samples holding a non-finite value; empty when all are finite
builtin_interfaces/Time source_wall_time    # wall-clock (system) time at which the source published this chunk; for end-to-end latency
uint64 stream_id                            # the source's identity: drawn at random when it starts (0: none given); a subscriber keeps the source it took first and refuses frames of any other (a forged id is what DDS security, SROS2, is for)
