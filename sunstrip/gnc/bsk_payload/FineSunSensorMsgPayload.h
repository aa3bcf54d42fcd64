/*
 * sunstrip's fine sun sensor output (sunstrip.gnc.basilisk.SunstripFss.fssOutMsg).
 *
 * Built into a Basilisk extension message (FineSunSensorMsg) with bsk-sdk by
 * sunstrip/gnc/bsk_payload/build.py; Basilisk itself has no fine-sun-sensor payload.
 */
#ifndef SUNSTRIP_FINE_SUN_SENSOR_MSG_PAYLOAD_H
#define SUNSTRIP_FINE_SUN_SENSOR_MSG_PAYLOAD_H

/*! A fine sun sensor's output: the Sun's angles in the sensor frame S, per axis. */
typedef struct {
    double timeTag;   //!< [s] exposure time of the measurement this output carries
    double angle[2];  //!< [rad] angle_x = atan2(s_x, s_z), angle_y = atan2(s_y, s_z) of the Sun in S; 0 where not valid
    int valid[2];     //!< [-] 1 where the axis gives an angle, else 0 (and always 0 for an axis the sensor does not measure)
    int flags[2];     //!< [-] flag bits: 1 no Sun, 2 truncated, 4 saturated, 8 non-finite, 16 outside the model's tables, 32 axis not measured, 64 partial Sun (penumbra)
} FineSunSensorMsgPayload;

#endif
