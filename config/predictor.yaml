# direction_predictor (lapcam_nodes/direction_predictor.py); docs/predictor.md.
/**:
  ros__parameters:
    image_topic: /camera/image_raw
    direction_topic: /lapcam/direction
    voice_topic: /lapcam/voice/text          # last surgeon text: language input of a vision-language model
    model_path: lapcam_nodes/models/direction_model.pt   # relative to the repository root unless absolute
    knowledge_base: ""                       # strategy KB the model must match ("" = not checked)
    quantize: none                           # none | int8 (dynamic int8 linear layers on CPU)
    threads: 1                               # torch threads (leave the other cores to the controller)
    min_axis_prob: 0.7                       # axis held when its top probability is below this (0: argmax);
                                             # 0.7: best mean accuracy on the validation split (docs/predictor.md)
    black_level: 8.0                         # mean grey below this: black frame -> hold
    saturated_share: 0.9                     # share of pixels at 250+ above this: saturated frame -> hold
    rate_hz: 10.0                            # inference rate on the newest frame
    stale_after_s: 0.5                       # newest frame older than this: hold
    ttl: 0.3                                 # s a published command stays valid in the controller
    voice_text_ttl: 5.0                      # s a voice text is used as language input
    reload_s: 5.0                            # retry period of a model file that did not load
