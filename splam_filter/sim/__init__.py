"""The simulated world: map files, MuJoCo scene, robot, camera and sensors."""
