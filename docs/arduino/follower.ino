// follower.ino: the hand-following robot, driven by the PID controller tuner exported.
//
// 1. Tune, then export the controller beside this sketch (see docs/export.md):
//      tuner export runs/<study>/results.json --format c --out docs/arduino/tuner_pid.h
//    Export with the settings of the real robot: wheel radius r, w_max = the motors' top
//    speed (TOP_SPEED below), and dt_kin = h (the robot moves continuously, not in the
//    paper's 2h steps).
// 2. Wire an HC-SR04 ultrasonic sensor (TRIG_PIN, ECHO_PIN) facing the hand, and a
//    two-channel H-bridge (L298N style: one PWM and one direction pin per side).
// 3. Needs a board with 64-bit double (Arduino Due, Zero/MKR, Nano 33, ESP32, Teensy) to
//    run tuner's numbers exactly; on AVR boards (Uno, Nano, Mega) double is 32-bit and the
//    controller runs with float rounding instead.
//
// Not compiled here: there is no Arduino toolchain in tuner's test environment. The test
// tests/test_export.py compiles this file as C++ against a stub Arduino.h
// (tests/arduino/Arduino.h) and drives a simulated robot with it.

#include "tuner_pid.h"

const int TRIG_PIN = 9;      // HC-SR04 trigger
const int ECHO_PIN = 10;     // HC-SR04 echo
const int LEFT_PWM = 5;      // H-bridge enable (PWM), left wheel
const int LEFT_DIR = 7;      // H-bridge direction, left wheel
const int RIGHT_PWM = 6;     // H-bridge enable (PWM), right wheel
const int RIGHT_DIR = 8;     // H-bridge direction, right wheel

const double SET_DISTANCE = 0.3;  // m: how far to stay from the hand
const double TOP_SPEED = 20.0;    // rad/s of the wheels at full PWM: measure your motors
const double SOUND_SPEED = 343.0; // m/s in air at 20 C
// The echo wait must fit in one step (h = 10 ms in paper mode): 7 ms is ~1.2 m. An
// HC-SR04 is specified for one ping per ~60 ms; at 100 Hz a time-of-flight sensor
// (VL53L1X and the like) fits better, or tune with the h your sensor allows.
const unsigned long ECHO_TIMEOUT_US = 7000UL;

// tuner's numbers hold only if the controller steps exactly every TUNER_PID_H seconds
const unsigned long STEP_US = (unsigned long)(TUNER_PID_H * 1e6 + 0.5);

tuner_pid pid;
unsigned long next_step_us;
double last_distance = SET_DISTANCE;

// The distance to the hand (m), from the echo time; keeps the last reading when no echo
// comes back (hand out of range), so a missed echo does not look like a jump.
double read_distance()
{
  digitalWrite(TRIG_PIN, LOW);
  delayMicroseconds(2);
  digitalWrite(TRIG_PIN, HIGH);
  delayMicroseconds(10);
  digitalWrite(TRIG_PIN, LOW);
  unsigned long echo_us = pulseIn(ECHO_PIN, HIGH, ECHO_TIMEOUT_US);
  if (echo_us > 0) {
    last_distance = echo_us * 1e-6 * SOUND_SPEED / 2.0;  // there and back
  }
  return last_distance;
}

// Both wheels at wheel speed w (rad/s): the 1-D motion tuner simulates.
void drive(double w)
{
  double duty = w / TOP_SPEED;
  if (duty > 1.0) duty = 1.0;
  if (duty < -1.0) duty = -1.0;
  int pwm = (int)(fabs(duty) * 255.0 + 0.5);
  digitalWrite(LEFT_DIR, w >= 0.0 ? HIGH : LOW);
  digitalWrite(RIGHT_DIR, w >= 0.0 ? HIGH : LOW);
  analogWrite(LEFT_PWM, pwm);
  analogWrite(RIGHT_PWM, pwm);
}

void setup()
{
  pinMode(TRIG_PIN, OUTPUT);
  pinMode(ECHO_PIN, INPUT);
  pinMode(LEFT_PWM, OUTPUT);
  pinMode(LEFT_DIR, OUTPUT);
  pinMode(RIGHT_PWM, OUTPUT);
  pinMode(RIGHT_DIR, OUTPUT);
  drive(0.0);
  tuner_pid_init(&pid);
  next_step_us = micros();
}

void loop()
{
  // wait for the next step (unsigned difference: correct across the micros() wrap)
  while ((long)(micros() - next_step_us) < 0) {
  }
  next_step_us += STEP_US;

  // tuner's error is e = ref - x with x the robot's position; with a sensor that sees the
  // hand, ref - x = distance - SET_DISTANCE (a farther hand means drive forward).
  double distance = read_distance();
#if TUNER_PID_DERIVATIVE_ON_MEASUREMENT
  // the derivative acts on minus the "measurement": here minus the distance, which equals
  // tuner's -x while the hand stands still (a moving hand enters the derivative too)
  double w = tuner_pid_step_rm(&pid, -SET_DISTANCE, -distance);
#else
  double w = tuner_pid_step(&pid, distance - SET_DISTANCE);
#endif
  drive(w);
}
