"""ODrive motor drivers over CAN (CANSimple protocol, python-can).

``protocol`` encodes and decodes the frames, ``drive`` is the two-wheel
:class:`hal.drive.WheelDrive` backend, ``emulator`` an emulated two-axis ODrive for
python-can's ``virtual`` interface, ``hardware`` the :class:`hal.hardware.Hardware`
bundle the hal peer opens as backend ``can``.
"""
