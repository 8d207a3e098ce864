"""Generate config/linear_motor.eds and config/steering_robot.eds (CiA 402 servo drives).

Usage: python scripts/gen_eds.py config
"""
import sys

RO, RW, CONST = "ro", "rw", "const"
U8, U16, U32, I8, I16, I32, REAL32, VSTR = 0x5, 0x6, 0x7, 0x2, 0x3, 0x4, 0x8, 0x9

def var(idx, name, dtype, access, default, pdo=False, sub=None, low=None, high=None):
    head = f"[{idx:04X}]" if sub is None else f"[{idx:04X}sub{sub:X}]"
    lines = [head, f"ParameterName={name}", "ObjectType=0x7", f"DataType=0x{dtype:04X}",
             f"AccessType={access}"]
    if default is not None:
        lines.append(f"DefaultValue={default}")
    if low is not None:
        lines.append(f"LowLimit={low}")
    if high is not None:
        lines.append(f"HighLimit={high}")
    lines.append(f"PDOMapping={1 if pdo else 0}")
    return "\n".join(lines) + "\n"

def record(idx, name, subs, otype=0x9):
    out = [f"[{idx:04X}]\nParameterName={name}\nObjectType=0x{otype:X}\nSubNumber={len(subs)}\n"]
    for s, (sname, dtype, access, default) in enumerate(subs):
        out.append(var(idx, sname, dtype, access, default, sub=s))
    return "\n".join(out)

def eds(kind):
    lm = kind == "linear_motor"
    title = "Linear motor servo drive (tie-rod actuator)" if lm else "Steering robot servo drive"
    objs = {}
    objs[0x1000] = var(0x1000, "Device type", U32, RO, "0x00020192")
    objs[0x1001] = var(0x1001, "Error register", U8, RO, 0)
    objs[0x1003] = record(0x1003, "Pre-defined error field", [("Number of errors", U8, RW, 0)] +
                          [(f"Standard error field {i}", U32, RO, 0) for i in range(1, 5)], otype=0x8)
    objs[0x1005] = var(0x1005, "COB-ID SYNC", U32, RW, "0x00000080")
    objs[0x1006] = var(0x1006, "Communication cycle period", U32, RW, 1000)
    objs[0x1008] = var(0x1008, "Manufacturer device name", VSTR, CONST, "epsrig LM-1" if lm else "epsrig SR-1")
    objs[0x1014] = var(0x1014, "COB-ID EMCY", U32, RO, "$NODEID+0x80")
    objs[0x1017] = var(0x1017, "Producer heartbeat time", U16, RW, 0)
    objs[0x1018] = record(0x1018, "Identity object", [("Number of entries", U8, RO, 4),
                          ("Vendor-ID", U32, RO, "0x00000E95"), ("Product code", U32, RO, 0x402 if lm else 0x403),
                          ("Revision number", U32, RO, 0x00010000), ("Serial number", U32, RO, 1)])
    for n in range(4):
        base = [0x200, 0x300, 0x400, 0x500][n]
        cob = f"$NODEID+0x{base:X}" if n < 2 else f"0x{0x80000000 + base:X}"
        objs[0x1400 + n] = record(0x1400 + n, f"RPDO {n + 1} communication parameter", [
            ("Highest sub-index supported", U8, RO, 5), ("COB-ID used by RPDO", U32, RW, cob),
            ("Transmission type", U8, RW, 255), ("Inhibit time", U16, RW, 0),
            ("Compatibility entry", U8, RW, 0), ("Event timer", U16, RW, 0)])
        objs[0x1600 + n] = record(0x1600 + n, f"RPDO {n + 1} mapping parameter",
                                  [("Number of mapped objects", U8, RW, 1 if n == 0 else 0)] +
                                  [(f"Mapped object {i}", U32, RW, "0x60400010" if (n == 0 and i == 1) else 0)
                                   for i in range(1, 9)])
        tbase = [0x180, 0x280, 0x380, 0x480][n]
        tcob = f"$NODEID+0x{tbase:X}" if n < 2 else f"0x{0x80000000 + tbase:X}"
        objs[0x1800 + n] = record(0x1800 + n, f"TPDO {n + 1} communication parameter", [
            ("Highest sub-index supported", U8, RO, 6), ("COB-ID used by TPDO", U32, RW, tcob),
            ("Transmission type", U8, RW, 255), ("Inhibit time", U16, RW, 0),
            ("Reserved", U8, RW, 0), ("Event timer", U16, RW, 0), ("SYNC start value", U8, RW, 0)])
        objs[0x1A00 + n] = record(0x1A00 + n, f"TPDO {n + 1} mapping parameter",
                                  [("Number of mapped objects", U8, RW, 1 if n == 0 else 0)] +
                                  [(f"Mapped object {i}", U32, RW, "0x60410010" if (n == 0 and i == 1) else 0)
                                   for i in range(1, 9)])
    # manufacturer: drive loop gains and the SYNC watchdog
    if lm:
        objs[0x2000] = var(0x2000, "Position loop Kp (N/m)", REAL32, RW, 1.0e5)
        objs[0x2001] = var(0x2001, "Position loop Kd (N s/m)", REAL32, RW, 6.0e3)
        objs[0x2002] = var(0x2002, "Velocity loop Kv (N s/m)", REAL32, RW, 2.0e4)
        objs[0x2003] = var(0x2003, "Position loop Ki (N/(m s))", REAL32, RW, 1.0e5)
    else:
        objs[0x2000] = var(0x2000, "Position loop Kp (1/s)", REAL32, RW, 40.0)
        objs[0x2001] = var(0x2001, "Position loop Kd (unused)", REAL32, RW, 0.0)
        objs[0x2002] = var(0x2002, "Velocity loop Kv (unused, velocity loop in the plant)", REAL32, RW, 0.0)
    objs[0x2010] = var(0x2010, "SYNC watchdog time (ms, 0 = off)", U16, RW, 10)
    objs[0x2100] = var(0x2100, "Velocity actual value 16 bit (10 increments of 0x606C)", I16, RO, 0, pdo=True)
    # CiA 402
    objs[0x603F] = var(0x603F, "Error code", U16, RO, 0, pdo=True)
    objs[0x6040] = var(0x6040, "Controlword", U16, RW, 0, pdo=True)
    objs[0x6041] = var(0x6041, "Statusword", U16, RO, 0, pdo=True)
    objs[0x605A] = var(0x605A, "Quick stop option code", I16, RW, 2)
    objs[0x605E] = var(0x605E, "Fault reaction option code", I16, RW, 2)
    objs[0x6060] = var(0x6060, "Modes of operation", I8, RW, 0, pdo=True)
    objs[0x6061] = var(0x6061, "Modes of operation display", I8, RO, 0, pdo=True)
    objs[0x6064] = var(0x6064, "Position actual value", I32, RO, 0, pdo=True)
    objs[0x606C] = var(0x606C, "Velocity actual value", I32, RO, 0, pdo=True)
    objs[0x6071] = var(0x6071, "Target torque", I16, RW, 0, pdo=True)
    objs[0x6072] = var(0x6072, "Max torque", U16, RW, 5000 if lm else 1000, pdo=True)
    objs[0x6076] = var(0x6076, "Motor rated torque", U32, RW, 1000000 if lm else 30000)
    objs[0x6077] = var(0x6077, "Torque actual value", I16, RO, 0, pdo=True)
    objs[0x607A] = var(0x607A, "Target position", I32, RW, 0, pdo=True)
    objs[0x607D] = record(0x607D, "Software position limit", [("Highest sub-index supported", U8, RO, 2),
                          ("Min position limit", I32, RW, -74000 if lm else -2147483648),
                          ("Max position limit", I32, RW, 74000 if lm else 2147483647)], otype=0x8)
    objs[0x6081] = var(0x6081, "Profile velocity", U32, RW, 50000 if lm else 20000, pdo=True)
    objs[0x6083] = var(0x6083, "Profile acceleration", U32, RW, 1000000 if lm else 2000000, pdo=True)
    objs[0x6084] = var(0x6084, "Profile deceleration", U32, RW, 1000000 if lm else 2000000, pdo=True)
    objs[0x6085] = var(0x6085, "Quick stop deceleration", U32, RW, 5000000 if lm else 10000000)
    objs[0x6087] = var(0x6087, "Torque slope", U32, RW, 1000000)
    objs[0x60FD] = var(0x60FD, "Digital inputs", U32, RO, 0, pdo=True)
    objs[0x60FF] = var(0x60FF, "Target velocity", I32, RW, 0, pdo=True)
    # supported modes: PP (bit0), PV (bit2), CSV (bit8), CST (bit9)
    objs[0x6502] = var(0x6502, "Supported drive modes", U32, RO, "0x00000205" if lm else "0x00000105")

    mand = [0x1000, 0x1001, 0x1018]
    opt = [k for k in sorted(objs) if k < 0x2000 and k not in mand] + [k for k in sorted(objs) if k >= 0x6000]
    manu = [k for k in sorted(objs) if 0x2000 <= k < 0x6000]
    units = ("Units: position 1 inc = 1 um, velocity 1 inc = 1 um/s, acceleration 1 inc = 1 um/s^2, "
             "torque/force per mille of 0x6076 (rated force in mN: 1000000 = 1000 N, so 1 per mille = 1 N)."
             if lm else
             "Units: position 1 inc = 2*pi/2^17 rad (17-bit encoder), velocity 1 inc = 1e-4 rad/s, "
             "acceleration 1 inc = 1e-4 rad/s^2, torque per mille of 0x6076 (rated torque in mNm).")
    s = [f"; epsrig {kind}.eds - {title}, CiA 402 servo drive.\n; {units}\n"
         "; Digital inputs 0x60FD: bit0 negative limit switch, bit1 positive limit switch, bit3 interlock"
         " (e-stop chain open).\n"
         "; 0x2010: the drive faults (EMCY 0x8100) when no SYNC arrives for this time while OPERATIONAL.\n"
         "; 0x2100: velocity actual value as INT16 in units of 10 velocity increments (fits a PDO with\n"
         ";        statusword and position).\n"
         "; Generated once by the epsrig developers; edit by hand if you adapt it to a real drive.\n",
         "[FileInfo]\nFileName=%s.eds\nFileVersion=1\nFileRevision=0\nEDSVersion=4.0\n"
         "Description=%s\nCreatedBy=epsrig\n" % (kind, title),
         "[DeviceInfo]\nVendorName=epsrig\nVendorNumber=0x00000E95\nProductName=%s\nProductNumber=0x%X\n"
         "RevisionNumber=0x00010000\nBaudRate_125=1\nBaudRate_250=1\nBaudRate_500=1\nBaudRate_1000=1\n"
         "SimpleBootUpMaster=0\nSimpleBootUpSlave=1\nGranularity=8\nDynamicChannelsSupported=0\n"
         "GroupMessaging=0\nNrOfRXPDO=4\nNrOfTXPDO=4\nLSS_Supported=0\n" % (title, 0x402 if lm else 0x403),
         "[DummyUsage]\nDummy0001=0\nDummy0002=1\nDummy0003=1\nDummy0004=1\nDummy0005=1\nDummy0006=1\nDummy0007=1\n"]
    for sec, keys in (("MandatoryObjects", mand), ("OptionalObjects", opt), ("ManufacturerObjects", manu)):
        s.append(f"[{sec}]\nSupportedObjects={len(keys)}\n" +
                 "".join(f"{i + 1}=0x{k:04X}\n" for i, k in enumerate(keys)))
    for k in mand + opt + manu:
        s.append(objs[k])
    return "\n".join(s)

for kind in ("linear_motor", "steering_robot"):
    with open(f"{sys.argv[1]}/{kind}.eds", "w") as f:
        f.write(eds(kind))
