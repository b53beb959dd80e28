"""People perception from a 2D laser at knee height: scan segmentation, a leg classifier, leg
pairing and a multi-target person tracker in the odometry frame.

Run-time dependencies are those of the robot runtime (numpy, onnxruntime) plus scipy's assignment
solver; the leg classifier is a small ensemble of gradient-boosted trees in ONNX, one for real
lasers (`models/legs.onnx`) and one for the simulator's (`models/legs_sim.onnx`), trained by
`sli-train legs`. `PeoplePerception` (sli.perception.pipeline) is the entry point.
"""
