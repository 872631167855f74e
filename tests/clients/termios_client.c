/*
 * A plain termios serial client, as a C/C++ Jetson program (a ROS node) would write one:
 * open(2) the port, cfmakeraw + cfsetspeed, no flush on open, read(2)/write(2).
 *
 *   termios_client PORT BAUD STEP...
 *
 * Steps run in order:
 *   w:TEXT   write TEXT and "\n"
 *   r:MS     read for MS milliseconds, copying every byte received to stdout
 *   s:MS     sleep MS milliseconds without reading (a stalled client)
 *   slow:MS:N:GAP  for MS milliseconds read at most N bytes, then sleep GAP ms (a slow reader)
 *   reopen   close the port and open it again (no flush)
 *   excl     claim the port exclusively (TIOCEXCL), as libserial's SerialPort::Open does; it is
 *            never released: the kernel drops the flag when the port's last user closes it
 *
 * Exit status 0, or 2 with a message on stderr if the port cannot be opened or set up.
 */
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

static speed_t speed_of(long baud) {
    switch (baud) {
    case 9600: return B9600;
    case 19200: return B19200;
    case 38400: return B38400;
    case 57600: return B57600;
    case 115200: return B115200;
    case 230400: return B230400;
    case 460800: return B460800;
    case 921600: return B921600;
    default: return B115200;
    }
}

static double now_ms(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec * 1e3 + ts.tv_nsec / 1e6;
}

static int open_port(const char *path, long baud) {
    int fd = open(path, O_RDWR | O_NOCTTY);
    if (fd < 0) {
        fprintf(stderr, "termios_client: open %s: %s\n", path, strerror(errno));
        exit(2);
    }
    struct termios t;
    if (tcgetattr(fd, &t) != 0) {
        fprintf(stderr, "termios_client: tcgetattr: %s\n", strerror(errno));
        exit(2);
    }
    cfmakeraw(&t);
    cfsetispeed(&t, speed_of(baud));
    cfsetospeed(&t, speed_of(baud));
    t.c_cc[VMIN] = 0;
    t.c_cc[VTIME] = 0;
    if (tcsetattr(fd, TCSANOW, &t) != 0) {
        fprintf(stderr, "termios_client: tcsetattr: %s\n", strerror(errno));
        exit(2);
    }
    return fd;
}

static void read_for(int fd, double ms, long max_bytes) {
    char buf[65536];
    double end = now_ms() + ms;
    long left = max_bytes;
    for (;;) {
        double rest = end - now_ms();
        if (rest <= 0 || left == 0) return;
        struct pollfd p = {fd, POLLIN, 0};
        if (poll(&p, 1, (int)(rest + 1)) <= 0) continue;
        size_t want = sizeof buf;
        if (max_bytes >= 0 && (long)want > left) want = (size_t)left;
        ssize_t n = read(fd, buf, want);
        if (n > 0) {
            fwrite(buf, 1, (size_t)n, stdout);
            if (max_bytes >= 0) left -= n;
        } else if (n < 0 && errno != EAGAIN && errno != EINTR) {
            return;
        }
    }
}

int main(int argc, char **argv) {
    if (argc < 3) {
        fprintf(stderr, "usage: termios_client PORT BAUD STEP...\n");
        return 2;
    }
    const char *path = argv[1];
    long baud = strtol(argv[2], NULL, 10);
    int fd = open_port(path, baud);
    for (int i = 3; i < argc; i++) {
        const char *step = argv[i];
        if (strncmp(step, "w:", 2) == 0) {
            size_t len = strlen(step + 2);
            char *line = malloc(len + 1);
            memcpy(line, step + 2, len);
            line[len] = '\n';
            if (write(fd, line, len + 1) < 0) fprintf(stderr, "termios_client: write: %s\n", strerror(errno));
            free(line);
        } else if (strncmp(step, "r:", 2) == 0) {
            read_for(fd, atof(step + 2), -1);
        } else if (strncmp(step, "s:", 2) == 0) {
            usleep((useconds_t)(atof(step + 2) * 1000));
        } else if (strncmp(step, "slow:", 5) == 0) {
            double ms = 0, gap = 0;
            long n = 0;
            sscanf(step + 5, "%lf:%ld:%lf", &ms, &n, &gap);
            double end = now_ms() + ms;
            while (now_ms() < end) {
                read_for(fd, 1, n);
                usleep((useconds_t)(gap * 1000));
            }
        } else if (strcmp(step, "excl") == 0) {
            if (ioctl(fd, TIOCEXCL) != 0) {
                fprintf(stderr, "termios_client: TIOCEXCL: %s\n", strerror(errno));
                return 2;
            }
        } else if (strcmp(step, "reopen") == 0) {
            close(fd);
            fd = open_port(path, baud);
        } else {
            fprintf(stderr, "termios_client: unknown step %s\n", step);
            return 2;
        }
        fflush(stdout);
    }
    close(fd);
    return 0;
}
