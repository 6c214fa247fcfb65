"""Camera input from outside the simulator.

Any OpenCV VideoCapture source, its calibration, and undistortion of the deck detections
handed to IBVS:

* :mod:`.capture` -- the newest-frame grabber thread (device index, file, RTSP/HTTP URL,
  GStreamer pipeline), grayscale, stamped at capture;
* :mod:`.calibration` -- intrinsics and distortion from a ROS camera_info YAML or an OpenCV
  calibration file (``cv2.FileStorage``);
* :mod:`.undistort` -- a tracker wrapper that re-fits each detected ellipse in the undistorted
  (ideal pinhole) image, so the mission servoes on undistorted features.
"""
