#!/bin/bash
# record cputime/etime of the a27 processes every 20 s
while true; do
  for pid in 31193 31194 31195; do
    if [ -d /proc/$pid ]; then
      echo "$(date +%T) $pid $(ps -o cputime=,etime= -p $pid)" >> /tmp/cpuwatch_$pid.log
    fi
  done
  sleep 20
  ls /proc/31193 /proc/31194 /proc/31195 >/dev/null 2>&1 || { [ -d /proc/31193 ] || [ -d /proc/31194 ] || [ -d /proc/31195 ] || break; }
done
