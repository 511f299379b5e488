"""MuJoCo rope scene, pick-and-drag execution, camera and mask rasteriser, episode collection."""
