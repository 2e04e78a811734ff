// Runs docs/arduino/follower.ino on a simulated robot: a hand at HAND_M, the robot starting
// at 0, an ideal ultrasonic sensor (echo time rounded to whole microseconds) and wheels that
// turn at the commanded PWM fraction of TOP_SPEED. Prints, per control step, when it was
// due (us), when it finished (us), the distance to the hand (m) and the signed PWM.
#include <stdio.h>
#include <stdlib.h>

#include "Arduino.h"
#include "follower.ino"

static const double HAND_M = 1.0;
static const double WHEEL_R = 0.05;
static unsigned long now_us = 0;
static double robot_x = 0.0;
static int pwm_left = 0, pwm_right = 0, dir_left = HIGH, dir_right = HIGH;

void pinMode(int, int) {}

void digitalWrite(int pin, int value)
{
    if (pin == LEFT_DIR) dir_left = value;
    if (pin == RIGHT_DIR) dir_right = value;
}

void analogWrite(int pin, int value)
{
    if (value < 0 || value > 255) exit(3);  // analogWrite takes 0..255
    if (pin == LEFT_PWM) pwm_left = value;
    if (pin == RIGHT_PWM) pwm_right = value;
}

void delayMicroseconds(unsigned int us) { now_us += us; }

unsigned long micros(void) { return now_us++; }

unsigned long pulseIn(int pin, int value, unsigned long timeout)
{
    if (pin != ECHO_PIN || value != HIGH) exit(4);
    double d = HAND_M - robot_x;
    unsigned long echo = d > 0.0 ? (unsigned long)(2.0 * d / SOUND_SPEED * 1e6 + 0.5) : 0UL;
    if (echo > timeout) echo = 0;
    now_us += echo ? echo : timeout;
    return echo;
}

int main(int argc, char **argv)
{
    long steps = argc > 1 ? atol(argv[1]) : 3000;
    setup();
    for (long k = 0; k < steps; k++) {
        loop();
        if (pwm_left != pwm_right || dir_left != dir_right) return 5;  // both wheels alike
        double w = (dir_left == HIGH ? 1.0 : -1.0) * pwm_left / 255.0 * TOP_SPEED;
        printf("%lu %lu %.17g %d\n", next_step_us - STEP_US, now_us, HAND_M - robot_x,
               dir_left == HIGH ? pwm_left : -pwm_left);
        robot_x += WHEEL_R * w * (STEP_US * 1e-6);
    }
    return 0;
}
