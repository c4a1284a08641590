/* embree_edge_leaks.c - Embree 3's leaks and double hits on the edge rays of
 * `rtxc bench --accuracy --dump-edge-rays DIR` (the same rays, the same rules as
 * rtx_apps::accuracy): for each of its folders (a scene at a placement), in Embree's
 * default mode and with RTC_SCENE_FLAG_ROBUST.
 *
 *   cc -std=c11 -O2 scripts/embree_edge_leaks.c -o /tmp/embree_edge_leaks -lembree3
 *   /tmp/embree_edge_leaks DIR/sibenik-as-given DIR/sibenik-moved-by-1e6
 *
 * Files of a folder: vertices.f32 (x y z per vertex), indices.u32 (three per triangle),
 * edge_rays.f32 (origin, direction, target distance per ray), owners.u32 (per ray: a
 * count, then the triangles that share the aimed-at edge or vertex).
 * A leak: the closest hit is neither before the target nor within 1e-3 of it. A double
 * hit: more than one owner hit within 1e-3 of the target (every hit enumerated by an
 * intersection filter that accepts none).
 */
#include <embree3/rtcore.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static void *read_all(const char *dir, const char *name, size_t *bytes) {
    char path[4096];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    FILE *f = fopen(path, "rb");
    if (!f) { fprintf(stderr, "embree_edge_leaks: cannot open %s\n", path); exit(1); }
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    void *buf = malloc((size_t)n + 1);
    if (!buf || fread(buf, 1, (size_t)n, f) != (size_t)n) { fprintf(stderr, "short read %s\n", path); exit(1); }
    fclose(f);
    *bytes = (size_t)n;
    return buf;
}

struct Enum { const unsigned *owners; unsigned n_owners; float target; unsigned found; };

/* The context of the enumerating query: Embree's, then ours (Embree hands the filter the
 * context it was given). */
struct Ctx { struct RTCIntersectContext base; struct Enum *e; };

/* Records an owner's hit at the target and accepts none (rtcIntersect1: N is 1, so the
 * ray and hit are a struct RTCRay and a struct RTCHit). */
static void filter(const struct RTCFilterFunctionNArguments *args) {
    struct Enum *e = ((struct Ctx *)args->context)->e;
    const struct RTCRay *ray = (const struct RTCRay *)args->ray;
    const struct RTCHit *hit = (const struct RTCHit *)args->hit;
    float t = ray->tfar;
    if (fabsf(t - e->target) <= 1e-3f * e->target)
        for (unsigned k = 0; k < e->n_owners; k++)
            if (e->owners[k] == hit->primID) { e->found++; break; }
    args->valid[0] = 0;
}

static void run(const char *dir, int robust) {
    size_t vb, ib, rb, ob;
    float *v = read_all(dir, "vertices.f32", &vb);
    unsigned *idx = read_all(dir, "indices.u32", &ib);
    float *rays = read_all(dir, "edge_rays.f32", &rb);
    unsigned *own = read_all(dir, "owners.u32", &ob);
    size_t nv = vb / 12, nt = ib / 12, nr = rb / 28;
    RTCDevice dev = rtcNewDevice(NULL);
    RTCScene scene = rtcNewScene(dev);
    rtcSetSceneFlags(scene, RTC_SCENE_FLAG_CONTEXT_FILTER_FUNCTION | (robust ? RTC_SCENE_FLAG_ROBUST : 0));
    RTCGeometry g = rtcNewGeometry(dev, RTC_GEOMETRY_TYPE_TRIANGLE);
    float *gv = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 12, nv);
    memcpy(gv, v, nv * 12);
    unsigned *gi = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 12, nt);
    memcpy(gi, idx, nt * 12);
    rtcSetGeometryIntersectFilterFunction(g, NULL);
    rtcCommitGeometry(g);
    rtcAttachGeometry(scene, g);
    rtcCommitScene(scene);
    size_t leaks = 0, doubles = 0, occluded = 0, at = 0;
    for (size_t i = 0; i < nr; i++) {
        const float *r = rays + 7 * i;
        unsigned n_owners = own[at];
        const unsigned *owners = own + at + 1;
        at += 1 + n_owners;
        float target = r[6];
        struct RTCRayHit rh;
        memset(&rh, 0, sizeof rh);
        rh.ray.org_x = r[0]; rh.ray.org_y = r[1]; rh.ray.org_z = r[2];
        rh.ray.dir_x = r[3]; rh.ray.dir_y = r[4]; rh.ray.dir_z = r[5];
        rh.ray.tnear = 0.0f; rh.ray.tfar = INFINITY; rh.ray.mask = 0xFFFFFFFF;
        rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
        struct RTCIntersectContext c;
        rtcInitIntersectContext(&c);
        rtcIntersect1(scene, &c, &rh);
        if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) leaks++;
        else if (fabsf(rh.ray.tfar - target) <= 1e-3f * target) {}
        else if (rh.ray.tfar < target) occluded++;
        else leaks++;
        /* Every hit, through a filter on the context. */
        struct Enum e = {owners, n_owners, target, 0};
        struct Ctx cx;
        rtcInitIntersectContext(&cx.base);
        cx.base.filter = filter;
        cx.e = &e;
        memset(&rh.hit, 0, sizeof rh.hit);
        rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
        rh.ray.tfar = INFINITY;
        rtcIntersect1(scene, &cx.base, &rh);
        if (e.found > 1) doubles++;
    }
    printf("{\"folder\": \"%s\", \"embree\": \"%s\", \"rays\": %zu, \"occluded\": %zu, \"leaks\": %zu, \"double_hits\": %zu}\n",
           dir, robust ? "robust" : "default", nr, occluded, leaks, doubles);
    rtcReleaseScene(scene);
    rtcReleaseGeometry(g);
    rtcReleaseDevice(dev);
    free(v); free(idx); free(rays); free(own);
}

int main(int argc, char **argv) {
    if (argc < 2) { fprintf(stderr, "usage: embree_edge_leaks DIR...\n"); return 1; }
    for (int i = 1; i < argc; i++) { run(argv[i], 0); run(argv[i], 1); }
    return 0;
}
