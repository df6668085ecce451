"""PyBullet simulator behind the HAL interfaces: world (world.py), cameras (camera.py),
drive (drive.py), the hardware bundle (hardware.py). See docs/simulator.md."""
