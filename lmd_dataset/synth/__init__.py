"""LMD-Synth: a synthetic, verifiable music + timed-lyrics + dance set in the JustLMD raw layout.

Modules: ``music`` (MIDI arrangements with exact beats, rendered by fluidsynth), ``lyrics``
(bar-grid lines and the gesture keywords), ``dance`` (procedural SMPL dancing with the keyword
gestures), ``gestures`` (detectors and the lyric-gesture accuracy), ``generate`` (song folders
and data sets), ``cli`` (``justlmd synth``). Everything it writes is marked synthetic.
"""
