# Parameters of the whole graph, read by run_pipeline.py. Every value can be overridden on the command
# line, e.g. `--set decoder.step=25` or the named options (--participant, --speed, --emg, ...).

ros:
  domain_id: auto          # auto = a free ROS_DOMAIN_ID chosen for this run (isolated from other runs)
  localhost_only: true     # DDS on loopback only (sockets bound to 127.0.0.1): a demo never reaches a lab's network
  peers: []                # with localhost_only false: hosts to discover by unicast (ROS_STATIC_PEERS), no multicast

source:
  kind: replay             # replay (WAY-EEG-GAL files), file (a lab's own recording) or lsl (live amplifier over Lab Streaming Layer)
  recording: ""            # file: an XDF file or one MNE reads (EDF, BDF, BrainVision .vhdr, FIF)
  channel_map: ""          # file: YAML channel map (eeg_source_node's README); empty = the decoder's names, V, the events' own names
  data_folder: ""          # folder holding P1..P12 as distributed; empty = the embedded synthetic stand-in
  participant: 1
  series: [3]              # the default models' test series (leave-one-series-out: series 3 held out)
  lifts: [1, 2, 3]         # 1-based lifts of the series; [] = all
  speed: 1.0               # replay speed factor; 0 = as fast as reliable delivery allows
  chunk_ms: 20.0           # ms of signal per published chunk
  repeat: 1                # replay: passes over the selection; 0 = loop until --duration or Ctrl-C (a soak)
  lsl_eeg_name: ""         # lsl: name of the EEG outlet ('' = any name)
  lsl_eeg_type: EEG        # lsl: type of the EEG outlet
  lsl_emg_name: ""         # lsl: name of the EMG outlet; with lsl_emg_type both empty = no EMG
  lsl_emg_type: ""
  ros_params: {}           # more of the node's own ROS parameters, passed as they are (its README lists them)

decoder:
  checkpoint: ""           # empty = the default model trained on the stand-in (EEG or EEG+EMG per use_emg)
  use_emg: false           # fuse EMG with EEG
  step: 50                 # samples between decoded windows (at 500 Hz)
  threads: 1               # torch threads
  ros_params: {}           # e.g. --set decoder.ros_params.max_batch=4

copilot:
  enabled: true            # false: the arm follows /decoder/midpoint directly
  checkpoint: ""           # empty = the default copilot of the default decoder
  target_retained_fraction: 0.8
  sensors: none            # what drives the state machine besides the EEG: none (EEG only, a deployed BCI),
                           # recorded (the participant's recorded grasp on /sensors/grasp: the paper's setting)
                           # or robot (the simulated robot's touch on /robot/touch); the copilot of that mode
  ros_params: {}

sim:
  enabled: true
  render: false            # write an MP4 clip and PNG stills of the arm to the run folder
  clock: auto              # auto: the replay's /clock with the replay source (the arm on the replay's timeline at any speed), the wall clock with a live one; or replay / wall
  ros_params: {}           # e.g. --set sim.ros_params.control_period_s=0.005 (a name the node lacks is refused)

record: ""                 # path of an MCAP file to record every topic to; empty = no recording

foxglove:                  # the live view (--foxglove): every topic served to Foxglove / Lichtblick over a WebSocket
  enabled: false
  port: 8765               # ws://127.0.0.1:8765 (0 = any free port, in graph.log)
  host: 127.0.0.1          # loopback only; --network serves it on every interface (0.0.0.0)
  ros_params: {}           # e.g. --set foxglove.ros_params.thin=['/emg/raw=10'] (bci_tools' README lists them)

run:
  out_dir: runs/latest     # the run's artifacts: report.txt/json, plots, clip, parameters
  on_node_death: stop      # stop (end the graph, exit 3) or restart (restart that node, up to max_restarts)
  nodes: all               # nodes started on this host (--nodes source / decoder,copilot,sim); the rest run elsewhere
  monitor: true            # this host waits for the whole graph, starts the source and writes the report
  duration_s: 0            # s; end the run after this (0 = when the source ends, or Ctrl-C for a live source)
  max_restarts: 2
  startup_timeout_s: 60    # s to wait for every node to come up and be discovered
  drain_timeout_s: 120     # s at most to wait after the source ends while the graph still drains (a backlog with nothing new for 5 s ends it sooner)
  shutdown_timeout_s: 4    # s each node gets to exit after SIGINT before it is terminated
  cpu_wakeup_latency_us: -1  # -1 = leave the CPUs' idle states alone; 0 = hold them polling while the graph runs (--low-latency; /dev/cpu_dma_latency, needs root)
  realtime_priority: 40     # SCHED_FIFO priority of the source at 1x (or below) and with a live source, sim +1, copilot +2, decoder +3; 0 = time-shared; refused without root or an rtprio limit (the report says)
