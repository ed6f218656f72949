/* A minimal C controller over lavl-runtime's C API.
 *
 *   gcc -O2 -std=c11 -Iruntime/capi/include runtime/capi/examples/controller.c \
 *       target/release/liblavl.a -lm -lpthread -ldl -o controller
 *   ./controller antmaze.bin [steps]
 *
 * Loads the blob into caller-owned memory, then runs `steps` control steps on synthetic
 * observations and prints every action (and the LAN value when the blob has it), then shows
 * what a NaN observation and a corrupted blob do. Exit status 0 only if all of that behaved.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "lavl.h"

static unsigned char *read_file(const char *path, size_t *len) {
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    unsigned char *buf = malloc(n > 0 ? (size_t)n : 1);
    if (buf && fread(buf, 1, (size_t)n, f) != (size_t)n) {
        free(buf);
        buf = NULL;
    }
    fclose(f);
    *len = (size_t)n;
    return buf;
}

int main(int argc, char **argv) {
    if (argc < 2) {
        fprintf(stderr, "usage: %s MODEL.bin [steps]\n", argv[0]);
        return 2;
    }
    int steps = argc > 2 ? atoi(argv[2]) : 3;
    size_t blob_len = 0;
    unsigned char *blob = read_file(argv[1], &blob_len);
    if (!blob) {
        fprintf(stderr, "cannot read %s\n", argv[1]);
        return 2;
    }

    /* All memory is ours: weight storage and the handle itself. Set up once, before the loop. */
    size_t weights = 0;
    char message[256];
    LavlStatus st = lavl_weights_len(blob, blob_len, &weights);
    if (st != LAVL_STATUS_OK) {
        fprintf(stderr, "lavl_weights_len: %s\n", lavl_status_name(st));
        return 1;
    }
    float *storage = malloc(weights * sizeof(float));
    void *handle_mem = aligned_alloc(lavl_handle_align(),
                                     (lavl_handle_size() + lavl_handle_align() - 1) /
                                         lavl_handle_align() * lavl_handle_align());
    LavlPolicy *policy = NULL;
    st = lavl_load(blob, blob_len, storage, weights, handle_mem, lavl_handle_size(), &policy,
                   message, sizeof message);
    if (st != LAVL_STATUS_OK) {
        fprintf(stderr, "lavl_load: %s: %s\n", lavl_status_name(st), message);
        return 1;
    }
    LavlDims d;
    lavl_dims(policy, &d);
    printf("dims obs %zu goal %zu action %zu subgoal %zu value %d hierarchical %d\n", d.obs_dim,
           d.goal_dim, d.action_dim, d.subgoal_dim, d.has_value, d.hierarchical);

    float *obs = calloc(d.obs_dim, sizeof(float));
    float *goal = calloc(d.goal_dim, sizeof(float));
    float *action = calloc(d.action_dim, sizeof(float));
    for (int t = 0; t < steps; t++) {
        for (size_t i = 0; i < d.obs_dim; i++) obs[i] = 0.01f * (float)i * (float)(t + 1) - 0.1f;
        for (size_t i = 0; i < d.goal_dim; i++) goal[i] = 0.5f - 0.02f * (float)i;
        st = lavl_step(policy, obs, d.obs_dim, goal, d.goal_dim, action, d.action_dim);
        if (st != LAVL_STATUS_OK) {
            fprintf(stderr, "lavl_step: %s\n", lavl_status_name(st));
            return 1;
        }
        printf("step %d action", t);
        for (size_t i = 0; i < d.action_dim; i++) printf(" %.9g", action[i]);
        if (d.has_value) {
            float v = 0.0f;
            st = lavl_value(policy, obs, d.obs_dim, goal, d.goal_dim, &v);
            if (st != LAVL_STATUS_OK) return 1;
            printf(" value %.9g", v);
        }
        printf("\n");
    }

    /* A NaN observation is refused and the previous action stays in place. */
    float before = action[0];
    obs[0] = NAN;
    st = lavl_step(policy, obs, d.obs_dim, goal, d.goal_dim, action, d.action_dim);
    printf("nan observation: %s, action kept: %d\n", lavl_status_name(st), action[0] == before);
    if (st != LAVL_STATUS_NON_FINITE_INPUT || action[0] != before) return 1;

    /* A wrong-length action buffer is refused too. */
    obs[0] = 0.0f;
    st = lavl_step(policy, obs, d.obs_dim, goal, d.goal_dim, action, d.action_dim + 1);
    printf("wrong length: %s\n", lavl_status_name(st));
    if (st != LAVL_STATUS_WRONG_LENGTH) return 1;

    /* A corrupted blob is refused with a message naming the problem. */
    blob[blob_len - 1] ^= 0x01;
    LavlPolicy *bad = NULL;
    st = lavl_load(blob, blob_len, storage, weights, handle_mem, lavl_handle_size(), &bad,
                   message, sizeof message);
    printf("corrupted blob: %s: %s\n", lavl_status_name(st), message);
    if (st != LAVL_STATUS_INVALID_BLOB || bad != NULL) return 1;

    free(obs);
    free(goal);
    free(action);
    free(handle_mem);
    free(storage);
    free(blob);
    return 0;
}
