"""Emulated CiA 402 drives of the simulated rig, one class per device (see
``docs/explanation/cia402.md``): the CANopen device (``node``), its PDO mapping (``pdo``), the
CiA 402 drive (``cia402_device``) and the linear motor and steering robot on top."""
