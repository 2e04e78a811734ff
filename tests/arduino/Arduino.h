// Stub of the few Arduino functions docs/arduino/follower.ino uses, for tests only:
// the "board" is a simulated robot in tests/arduino/harness.cpp.
#ifndef ARDUINO_STUB_H
#define ARDUINO_STUB_H

#include <math.h>

#define LOW 0
#define HIGH 1
#define INPUT 0
#define OUTPUT 1

void pinMode(int pin, int mode);
void digitalWrite(int pin, int value);
void analogWrite(int pin, int value);
void delayMicroseconds(unsigned int us);
unsigned long micros(void);
unsigned long pulseIn(int pin, int value, unsigned long timeout);

#endif
